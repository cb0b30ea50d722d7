"""NodeWatch: lost after the lease, back with the next heartbeat, missing until first heard."""

from llm_nar_ros.core.liveness import NodeWatch


def test_lost_after_the_lease_and_back_with_the_next_beat():
    w = NodeWatch(lease_s=1.0, required=("/a", "/b"), started=0.0)
    assert w.missing() == ["/a", "/b"] and w.check(5.0) == ([], [])   # never heard: missing, not lost
    w.beat("/a", 5.0, pid=10)
    assert w.missing() == ["/b"]
    assert w.check(5.9) == ([], [])
    assert w.check(6.1) == (["/a"], []) and w.check(6.5) == ([], [])  # reported once
    assert w.lost_longest(7.1) == 1.0
    assert w.beat("/a", 7.2, pid=11) is True                           # another process: a restart
    assert w.check(7.3) == ([], ["/a"]) and not w.lost


def test_only_required_nodes_are_watched():
    w = NodeWatch(lease_s=1.0, required=("/a",), started=0.0)
    w.beat("/probe", 0.0)
    w.beat("/a", 0.0)
    assert w.check(2.0) == (["/a"], [])    # the probe went away too, and is nobody's business


def test_names_are_fully_qualified():
    assert NodeWatch.names(["a", "/b"]) == ("/a", "/b")


def test_a_local_process_that_exited_is_lost_before_the_lease():
    alive = {10: True}
    w = NodeWatch(lease_s=1.0, required=("/a", "/remote"), started=0.0)
    w.beat("/a", 5.0, pid=10, local=True)
    w.beat("/remote", 5.0, pid=10, local=False)          # same pid number on another machine: not ours to check
    assert w.check(5.05, lambda pid: alive[pid]) == ([], [])
    alive[10] = False
    assert w.check(5.1, lambda pid: alive[pid]) == (["/a"], [])   # 0.1 s after its last beat, not 1 s
    assert "pid 10" in w.why_lost("/a", 5.1) and "exited" in w.why_lost("/a", 5.1)
    assert w.beat("/a", 5.12, pid=10, local=True) is False          # a late sample of the dead process
    assert w.check(5.2, lambda pid: alive[pid]) == ([], [])          # does not bring it back
    assert w.beat("/a", 6.0, pid=11, local=True) is True             # a new process does
    alive[11] = True
    w.beat("/remote", 6.0, pid=10, local=False)
    assert w.check(6.05, lambda pid: alive[pid]) == ([], ["/a"])
    assert w.check(7.1, lambda pid: alive[pid]) == (["/a", "/remote"], [])  # the remote one only by its lease
    assert "silent for" in w.why_lost("/remote", 7.1)
