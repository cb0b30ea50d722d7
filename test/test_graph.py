"""The whole fleet graph over real DDS: scripts/bringup.sh runs every node and finishes an episode."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from llm_nar_ros.domains import domain
from support.ros_env import isolated_env


def graph_domain(index: int) -> int:
    """The index-th domain of the tests-graph block (llm_nar_ros.domains): one per bring-up below."""
    return domain("tests-graph", index)

ROOT = Path(__file__).resolve().parents[1]
INSTALLED = (ROOT / "install/llm_nar_ros/lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
             / "site-packages/llm_nar_ros")   # the package the nodes run


def bringup(params: str, domain: int, tmp_path: Path, speedup: float = 4.0,
            planner: str = "expert", *extra: str) -> tuple[dict, subprocess.CompletedProcess]:
    """Run one episode; ``params`` is a file name under params/ or a path; ``extra``: more bringup.sh options."""
    env = isolated_env(None)   # bringup.sh is given --domain
    proc = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / params), "--planner", planner,
                           "--domain", str(domain), "--speedup", str(speedup), "--timeout", "240",
                           "--log-dir", str(tmp_path / "logs"), *extra],
                          capture_output=True, text=True, timeout=300, env=env)
    lines = proc.stdout.strip().splitlines()
    assert lines, proc.stderr
    return json.loads(lines[-1]), proc


def diagnosis(proc: subprocess.CompletedProcess, logs: Path) -> str:
    return proc.stderr + "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-15:])
                                 for f in sorted(logs.glob("*.log")))


def check_expert_episode(result: dict, proc: subprocess.CompletedProcess, logs: Path) -> None:
    """An expert episode as bring-up promises it: exit 0, every robot home without an executed collision, the
    metrics and the picture written, and exactly what it started stopped (no pids file, every node's log)."""
    why = diagnosis(proc, logs)
    assert proc.returncode == 0, why
    assert result["finished"] is True and result["success_rate"] == 1.0, why
    assert result["ok"] is True and result["reason"] == "all_at_goal" and result["fleet"]
    assert result["csr"] is True
    assert result["executed_collisions"] == 0
    assert result["steps"] >= 1 and 0 < result["average_step"] <= 1
    assert Path(result["picture"]).is_file()
    assert not (logs / "pids").exists()
    for name in ("kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor"):
        assert (logs / f"{name}.log").is_file(), name


def _output_has(path: Path, pattern: str) -> bool:
    return path.is_file() and re.search(pattern, path.read_text()) is not None


def _start(cmd: list, log: Path, env: dict, cwd: Path) -> subprocess.Popen:
    """A process in its own process group, its output into ``log``."""
    with log.open("w") as out:
        return subprocess.Popen([str(c) for c in cmd], stdout=out, stderr=subprocess.STDOUT, env=env, cwd=cwd,
                                start_new_session=True)


def _stop(*procs: subprocess.Popen) -> None:
    """SIGINT to each process group (every node stops cleanly on it), SIGKILL for what is left after 30 s."""
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def _same_steps(steps) -> list[tuple]:
    """What a step is, whoever recorded it: its number, cells, end flag and joint action (not its stamp)."""
    return [(s.step, s.positions, s.done, s.recorded) for s in steps]


@pytest.mark.slow
def test_expert_graph_records_and_its_replay_gives_every_step_again(tmp_path):
    """The room with the expert, recorded twice: by `bringup.sh --record` and by `scripts/record.sh` beside the
    graph (bags named relative to the caller's working directory, as the README does). The episode finishes
    cleanly; both bags hold every state from step 0 to the final one with its joint action, the same in both;
    the expert re-run offline (`llm-nar replay`) gives every recorded action again; the views in the bag
    follow the steps.
    Then `scripts/replay.sh` plays the bring-up bag's states and joint actions onto another domain, recorded
    again by record.sh: every step, its cells and its joint action come back identical."""
    from llm_nar_ros.bags.offline import recorded_steps

    params = ROOT / "params" / "room-5x4_agents-4.yaml"
    env = dict(isolated_env(None), ROS_LOG_DIR=str(tmp_path / "ros"))   # the scripts are given --domain
    live = graph_domain(0)
    beside = _start([ROOT / "scripts/record.sh", "beside.bag", "--params", params, "--domain", live],
                    tmp_path / "record.log", env, tmp_path)
    try:
        _wait(lambda: _output_has(tmp_path / "record.log", r"recording \d+ topics"), 120, "record.sh's recorder")
        proc = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(params), "--domain", str(live), "--speedup",
                               "4.0", "--timeout", "240", "--record", "live.bag", "--log-dir", str(tmp_path / "logs")],
                              capture_output=True, text=True, timeout=300, env=env, cwd=tmp_path)
    finally:
        if beside.poll() is None:
            os.kill(beside.pid, signal.SIGINT)   # Ctrl-C to the script: it stops its recorder, which closes the bag
        beside.wait(timeout=60)
    logs = tmp_path / "logs"
    assert proc.stdout.strip(), diagnosis(proc, logs)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    check_expert_episode(result, proc, logs)
    assert beside.returncode == 130, (tmp_path / "record.log").read_text()
    for bag in ("live.bag", "beside.bag"):
        assert (tmp_path / bag / "metadata.yaml").is_file(), f"{bag} was not closed"

    # Every state from step 0 to the final one, and the final one is the finished episode; both recorders agree.
    steps = recorded_steps(tmp_path / "live.bag")
    assert [s.step for s in steps] == list(range(result["steps"] + 1))
    assert steps[-1].done and steps[0].episode == result["episode"]
    assert all(s.recorded is not None for s in steps[:-1]) and {s.planner for s in steps[:-1]} == {"expert"}
    assert _same_steps(recorded_steps(tmp_path / "beside.bag")) == _same_steps(steps)
    # `llm-nar replay` (README "Recording and replaying runs"): the expert again gives what it gave.
    out = subprocess.run(["llm-nar", "replay", "live.bag", "--json"], capture_output=True, text=True, timeout=300,
                         env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    *rows, summary = map(json.loads, out.stdout.splitlines())
    assert [r["step"] for r in rows] == list(range(result["steps"])) and all(r["same"] for r in rows), rows
    assert (summary["steps"], summary["differ"]) == (result["steps"], 0), summary
    # The views in the bag (fleet_view runs in every bring-up): markers and TF follow the recorded steps.
    from support.views import check_recorded_views
    seen = check_recorded_views(tmp_path / "live.bag", params)
    assert seen["states"] == result["steps"] + 1 and seen["plans"] >= 1, seen

    # replay.sh into record.sh: the live bag's states and actions played onto another domain and recorded again
    # come back step for step (--wait-for 1: the recorder's subscriptions are matched before the first message;
    # bag_play waits for the reliable readers' acks before it exits). What live nodes make of replayed mocap
    # poses is test/nodes/test_bag_replay.py's check, on a committed bag.
    env["ROS_DOMAIN_ID"] = str(graph_domain(4))
    again = _start([ROOT / "scripts/record.sh", "replayed.bag", "--topics", "mapf/state mapf/joint_action"],
                   tmp_path / "record-replay.log", env, tmp_path)
    try:
        _wait(lambda: _output_has(tmp_path / "record-replay.log", r"recording \d+ topics"), 120,
              "the recorder of the replay")
        play = subprocess.run([str(ROOT / "scripts/replay.sh"), "live.bag", "--rate", "8", "--wait-for", "1",
                               "--topics", "mapf/state mapf/joint_action"], capture_output=True, text=True,
                              timeout=300, env=env, cwd=tmp_path)
        assert play.returncode == 0, play.stdout + play.stderr   # ends by itself after the last message
        assert re.search(r"played \d+ messages", play.stdout + play.stderr), play.stdout + play.stderr
    finally:
        _stop(again)
    assert (tmp_path / "replayed.bag" / "metadata.yaml").is_file(), (tmp_path / "record-replay.log").read_text()
    replayed = recorded_steps(tmp_path / "replayed.bag")
    assert _same_steps(replayed) == _same_steps(steps), (tmp_path / "record-replay.log").read_text()


def _pids(log_dir: Path) -> list[int]:
    f = log_dir / "pids"
    return [int(line.split()[0]) for line in f.read_text().splitlines()] if f.exists() else []


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is gone for our purposes.
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().split()[2] != "Z"


def _wait(predicate, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.1)


KEEPS_SIGTERM = ROOT / "test" / "support" / "ros2_keeps_sigterm"  # a `ros2 run` that, like the real one, keeps SIGTERM


def _group(pgid: int) -> list[int]:
    """Every process of a process group (the launcher and the node it started)."""
    out = subprocess.run(["pgrep", "-g", str(pgid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _no_sigterm_env(domain: int) -> dict:
    env = isolated_env(domain)
    env["PATH"] = f"{KEEPS_SIGTERM}:{env['PATH']}"
    return env


@pytest.mark.slow
def test_sigterm_stops_every_node_and_closes_the_bag_whatever_ros2_run_forwards(tmp_path):
    """bring-up under a `ros2 run` that does not pass SIGTERM on (as the real one): SIGTERM to bring-up
    stops exactly the started processes, launchers and nodes, and the recorder writes its bag's metadata."""
    logs, bag = tmp_path / "logs", tmp_path / "bag"
    proc = subprocess.Popen([str(ROOT / "scripts/bringup.sh"), str(ROOT / "params" / "room-5x4_agents-4.yaml"),
                             "--domain", str(graph_domain(2)), "--log-dir", str(logs), "--record", str(bag)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=_no_sigterm_env(graph_domain(2)))
    _wait(lambda: len(_pids(logs)) == 8, 90, "six nodes (fleet_view too), the episode monitor and the recorder")
    _wait(lambda: all(len(_group(g)) >= 2 for g in _pids(logs)), 60, "every launcher's node")
    started = [p for g in _pids(logs) for p in _group(g)]
    assert all(_alive(p) for p in started)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 130, err
    _wait(lambda: not any(_alive(p) for p in started), 60, "every launcher and node to stop")
    assert not (logs / "pids").exists()
    assert (bag / "metadata.yaml").is_file(), "the recorder was not closed"


# SIGKILL to bring-up (no trap runs; every node stops by itself, teardown.sh finds nothing left) is the fault
# bringup_sigkill of test/faults, injected mid-episode.


@pytest.mark.slow
def test_teardown_stops_nodes_left_running_by_group(tmp_path):
    """Nodes of a bring-up whose supervisor watch is off (LLM_NAR_SUPERVISOR_PID unset) are stopped by
    teardown.sh, by process group."""
    logs = tmp_path / "logs"
    logs.mkdir()
    env = isolated_env(graph_domain(5))
    env.pop("LLM_NAR_SUPERVISOR_PID", None)
    # Started by a `ros2 run` that keeps SIGTERM to itself: only stopping the whole group reaches the node.
    procs = [subprocess.Popen([str(KEEPS_SIGTERM / "ros2"), "run", "llm_nar_ros", name, "--ros-args",
                               "--params-file", str(ROOT / "params" / "room-5x4_agents-4.yaml")], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
             for name in ("kinematic_sim", "dispatcher")]
    (logs / "pids").write_text("".join(f"{p.pid} {n}\n" for p, n in zip(procs, ("kinematic_sim", "dispatcher"))))
    _wait(lambda: all(len(_group(p.pid)) >= 2 for p in procs), 60, "both launchers' nodes")
    started = [q for p in procs for q in _group(p.pid)]
    out = subprocess.run([str(ROOT / "scripts/teardown.sh"), str(logs)], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    for p in procs:
        p.wait(timeout=30)
    _wait(lambda: not any(_alive(q) for q in started), 30, "the nodes, not only their launchers, to stop")
    assert out.stdout.count("stopped ") == 2 and not (logs / "pids").exists()


def check_nar_episode(result: dict, proc: subprocess.CompletedProcess, logs: Path, t_max: int) -> None:
    why = diagnosis(proc, logs)
    assert proc.returncode == 0, why
    assert result["finished"] is True and result["executed_collisions"] == 0, why
    assert 0.0 <= result["success_rate"] <= 1.0 and 0 < result["average_step"] <= 1
    assert 1 <= result["steps"] <= t_max and isinstance(result["csr"], bool)
    assert "planner nar (gnn_nar)" in proc.stderr
    assert (logs / "gnn_nar.log").is_file() and not (logs / "expert.log").exists()
    assert "driving the fleet" in (logs / "gnn_nar.log").read_text()
    assert not (logs / "pids").exists()


def _params_with_checkpoint(tmp_path: Path, checkpoint: Path) -> Path:
    import yaml

    doc = yaml.safe_load((ROOT / "params" / "room-5x4_agents-4.yaml").read_text())
    doc["/**/gnn_nar"]["ros__parameters"]["checkpoint"] = str(checkpoint)
    path = tmp_path / "room-nar.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.slow
def test_nar_bringup_stops_at_once_when_the_checkpoint_is_missing(tmp_path):
    missing = tmp_path / "no-such.pt"
    env = isolated_env(None)   # bringup.sh is given --domain
    # An episode timeout of an hour and a run limit of 5 min: ending at all means bring-up did not wait for
    # the episode timeout (no wall-clock bound to meet on a busy machine).
    proc = subprocess.run([str(ROOT / "scripts/bringup.sh"), str(_params_with_checkpoint(tmp_path, missing)),
                           "--planner", "nar", "--domain", str(graph_domain(6)), "--timeout", "3600", "--log-dir",
                           str(tmp_path / "logs")], capture_output=True, text=True, timeout=300, env=env)
    assert proc.returncode == 2, proc.stderr
    assert "gnn_nar stopped before the episode finished" in proc.stderr
    assert str(missing) in proc.stderr and "no such checkpoint file" in proc.stderr
    assert not (tmp_path / "logs" / "pids").exists()


@pytest.mark.slow
def test_llm_nar_graph_with_the_embedded_llm_finishes_the_room(tmp_path):
    """The paper's seven processes as `make demo` runs them (scripts/demo.sh: the room, `--planner llm_nar`, the
    shipped weights llm_nar_ros/weights/fusion.pt and gnn_nar.pt, the fusion's realtime timing): the embedded
    SmolLM2 (llm_prompter), gnn_nar (X_L, not driving) and fusion (driving) bring every robot home with no
    executed collision, as the README says of the demo. What demo.sh counts from fusion.log holds: every step
    acted on the fusion (with a fresh or a stale LLM answer) or on the NAR alone (none), each NAR-alone step
    raised its fusion_degraded event, and the counts add up to the episode's steps."""
    import collections

    weights = INSTALLED / "weights"
    for name in ("fusion.pt", "gnn_nar.pt"):
        if not (weights / name).is_file():
            pytest.fail(f"{weights / name} is missing: run `make build` (the weights ship in llm_nar_ros/weights/)")
    result, proc = bringup("room-5x4_agents-4.yaml", graph_domain(11), tmp_path, 4.0, "llm_nar")
    logs = tmp_path / "logs"
    why = diagnosis(proc, logs)
    assert proc.returncode == 0, why
    assert result["finished"] is True and result["executed_collisions"] == 0, why
    # The shipped weights bring all four robots home within T_max = 3 x side, with or without the LLM's answers
    # (on the NAR alone the same weights need 10 steps).
    assert result["ok"] is True and result["reason"] == "all_at_goal" and result["success_rate"] == 1.0, why
    assert result["csr"] is True and 1 <= result["steps"] <= 15 and 0 < result["average_step"] <= 1, why
    assert Path(result["picture"]).is_file()
    assert "planner llm_nar (llm_prompter gnn_nar fusion)" in proc.stderr
    for name in ("kinematic_sim", "mocap", "grid_state", "llm_prompter", "gnn_nar", "fusion", "dispatcher",
                 "episode_monitor"):
        assert (logs / f"{name}.log").is_file(), name
    assert not (logs / "expert.log").exists() and not (logs / "pids").exists()
    assert "embedded SmolLM2" in (logs / "llm_prompter.log").read_text()
    gnn_log = (logs / "gnn_nar.log").read_text()
    assert "not driving" in gnn_log and f"checkpoint {weights / 'gnn_nar.pt'}," in gnn_log, gnn_log
    fusion_log = (logs / "fusion.log").read_text()
    assert (f"checkpoint {weights / 'fusion.pt'} " in fusion_log and f"NAR {weights / 'gnn_nar.pt'}," in fusion_log
            and "mode llm_nar" in fusion_log and "timing realtime" in fusion_log), fusion_log
    # demo.sh's count: what the fusion acted on and which LLM answer it used, step by step.
    acted = re.findall(r"step (\d+): acted on (\w+) after [\d.]+ ms \(LLM answer (\w+)", fusion_log)
    assert [int(k) for k, _, _ in acted] == list(range(result["steps"])), why
    # Whether the embedded LLM answers within the step budget depends on how busy the machine is, so the share
    # of fused steps is not judged here (bench/llm.py and bench/realtime.py measure it); what must hold on any
    # machine: a fused step used a fresh or stale answer, a NAR-alone step none, and raised its fusion_degraded.
    pairs = collections.Counter((src, use) for _, src, use in acted)
    assert set(pairs) <= {("llm_nar", "fresh"), ("llm_nar", "stale"), ("nar", "none")}, acted
    sources = collections.Counter(src for _, src, _ in acted)
    assert sum(sources.values()) == result["steps"]
    assert result["events"].get("fusion_degraded", 0) == sources["nar"], (acted, result["events"])


@pytest.mark.slow
def test_two_fleets_in_two_namespaces_run_side_by_side_on_one_domain(tmp_path):
    """`bringup.sh --namespace fleetA --planner nar` (the room, driven by the GNN-NAR on the shipped weights)
    and `--namespace fleetB` (the empty 8x8 map with the expert, on fleet frames: `pose_topics: fleet`, one
    PoseArray per frame as make-params writes from 32 robots on) at once on one ROS domain, both files with the
    same robot names: each finishes its own episode as a lone bring-up must (exit 0, every robot home, no
    executed collision, metrics, picture, logs, nothing left running), under its own fleet id, and nothing of
    one reached the other. fleetA's bag holds only /fleetA topics (/clock remapped
    to /fleetA/clock: two simulators' clocks would otherwise mix) and only its own fleet's events; no node of
    either logged a message, heartbeat or finish of another fleet; fleetB's mocap read no per-robot topic."""
    from llm_nar_ros.bags.reader import TYPESTORE, BagReader
    from llm_nar_ros.nar.checkpoint import DEFAULT_CHECKPOINT

    if not DEFAULT_CHECKPOINT.is_file():
        pytest.fail(f"the trained GNN-NAR weights are missing ({DEFAULT_CHECKPOINT})")
    # The node runs the installed package: its copy of the weights comes with `make build`.
    installed = INSTALLED / "weights" / DEFAULT_CHECKPOINT.name
    if not installed.is_file():
        pytest.fail(f"{installed} is missing: run `make build` after adding the weights")
    text = (ROOT / "params" / "empty-8-8_agents-4.yaml").read_text()
    assert "pose_topics: per_robot" in text and "robots: [limo1, limo2, limo3, limo4]" in text
    frames = tmp_path / "empty-frames.yaml"
    frames.write_text(text.replace("pose_topics: per_robot", "pose_topics: fleet"))
    files = {"fleetA": ROOT / "params" / "room-5x4_agents-4.yaml", "fleetB": frames}
    env = isolated_env(None)   # bringup.sh is given --domain
    bag = tmp_path / "fleetA.bag"
    runs = {}
    for ns, params in files.items():
        out, err = (tmp_path / f"{ns}.out").open("w"), (tmp_path / f"{ns}.err").open("w")
        cmd = [str(ROOT / "scripts/bringup.sh"), str(params), "--domain", str(graph_domain(7)),
               "--speedup", "2.0", "--timeout", "240", "--namespace", ns, "--log-dir", str(tmp_path / ns)]
        runs[ns] = subprocess.Popen(cmd + (["--record", str(bag), "--planner", "nar"] if ns == "fleetA" else []),
                                    stdout=out, stderr=err, text=True, env=env)
    results = {}
    for ns, proc in runs.items():
        proc.wait(timeout=300)
        err, logs = (tmp_path / f"{ns}.err").read_text(), tmp_path / ns
        done = subprocess.CompletedProcess(proc.args, proc.returncode, (tmp_path / f"{ns}.out").read_text(), err)
        assert done.stdout.strip(), diagnosis(done, logs)
        results[ns] = result = json.loads(done.stdout.strip().splitlines()[-1])
        if ns == "fleetA":
            check_nar_episode(result, done, logs, t_max=15)  # 3 x side of the room
            # The trained weights bring all four robots home (offline the same policy needs 10 steps).
            assert result["success_rate"] == 1.0 and result["csr"] is True and Path(result["picture"]).is_file(), \
                diagnosis(done, logs)
        else:
            check_expert_episode(result, done, logs)
        assert f"fleet {result['fleet']}, domain {graph_domain(7)}, namespace /{ns}," in err, err
        assert f"[{ns}.dispatcher]: dispatcher ready" in (logs / "dispatcher.log").read_text()
        for log in sorted(logs.glob("*.log")):
            assert not re.search(r"of fleet|ignored an episode_finish", log.read_text()), log
    assert "sim/poses (one PoseArray per frame)" in (tmp_path / "fleetB" / "mocap.log").read_text()
    assert results["fleetA"]["fleet"] != results["fleetB"]["fleet"]
    reader = BagReader(bag)
    assert all(t.startswith("/fleetA/") for t in reader.topics), sorted(reader.topics)
    assert {"/fleetA/clock", "/fleetA/mapf/state", "/fleetA/mapf/events"} <= set(reader.topics)
    fleets = {json.loads(TYPESTORE.deserialize_cdr(raw, "std_msgs/msg/String").data).get("fleet")
              for _, _, _, raw in reader.messages(["/fleetA/mapf/events", "/fleetA/mapf/state"])}
    assert fleets == {results["fleetA"]["fleet"]}, fleets
