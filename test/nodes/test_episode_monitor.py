"""episode_monitor as an installed process over real DDS: its live timeout."""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
WAIT = 60.0  # s: deadline of every wait, reached only when something is broken


def test_timeout_s_changes_while_running_and_fixed_parameters_are_refused(launch, probe):
    """`ros2 param set /episode_monitor timeout_s 1.0` (the SetParameters service) ends a monitor started with
    an hour's timeout and no episode at once (exit 3, naming the new value): the change took effect. A bad
    value and the read-only picture and log_dir are refused and change nothing."""
    node = launch("episode_monitor", "-p", "episode_monitor:timeout_s:=3600.0", params=ROOM)
    for bad in ({"timeout_s": 0.5}, {"timeout_s": 5}):   # below the 1 s floor; an integer for a double
        [result] = probe.set_parameters("/episode_monitor", **bad)
        assert not result.successful and result.reason, bad
    for fixed in ({"picture": "/tmp/tracks.png"}, {"log_dir": "/tmp"}, {"t_max": 3}):
        [result] = probe.set_parameters("/episode_monitor", **fixed)
        assert not result.successful and "read-only" in result.reason, (fixed, result.reason)
    assert node.proc.poll() is None
    [result] = probe.set_parameters("/episode_monitor", timeout_s=1.0)
    assert result.successful, result.reason
    assert node.proc.wait(timeout=WAIT) == 3, node.output()
    out = node.output()
    assert "/episode_monitor: parameter timeout_s: 3600.0 -> 1.0" in out
    assert "no finished episode within timeout_s 1.0 s" in out
