"""Every fleet parameter without a safe default is required: a params file that lacks one stops every node that
takes the fleet parameters at start-up, with exit 2 and one ``error:`` line naming the key and the file.

The nodes are the package's entry points (setup.py) less those that take no fleet parameters; each runs as a
real process (``ros2 run`` through the ``launch`` fixture), all of one test at once (each only starts, reads its
parameters and stops).
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml
from std_msgs.msg import String

from llm_nar_ros.core.fleet_config import FLEET_PARAMETERS, OPTIONAL_DEFAULTS, REQUIRED_PARAMETERS
from llm_nar_ros.nodes.common import HEARTBEAT_TOPIC, RELIABLE_QOS

ROOT = Path(__file__).resolve().parents[2]
ROOM = ROOT / "params" / "room-5x4_agents-4.yaml"
# Entry points that take no fleet parameters, and why.
NOT_FLEET = {"llm-nar": "the command-line tool, not a node", "bag_play": "plays a bag's topics back",
             "fleet_probe": "looks for another graph of the same node names before a bring-up"}
# What a node needs before it reads the fleet (bag_record refuses to start without its output directory).
EXTRA_ARGS = {"bag_record": lambda tmp: ("-p", f"output:={tmp / 'bag'}")}
# What a node that publishes no heartbeats logs once it has taken the file.
TOOK_THE_FILE = {"bag_record": "]: recording "}
WAIT = 180.0  # s: all of them start at once on a busy machine (the torch nodes take seconds of CPU each)


def fleet_nodes() -> list[str]:
    """The node executables of setup.py that take the fleet parameters."""
    names = re.findall(r'"([a-z_-]+) = llm_nar_ros\.', (ROOT / "setup.py").read_text())
    assert set(NOT_FLEET) <= set(names), "NOT_FLEET names an entry point setup.py no longer has"
    return [n for n in names if n not in NOT_FLEET]


def without(key: str, tmp_path: Path) -> Path:
    """The room params file with the line of ``key`` in its '/**' section left out."""
    lines = ROOM.read_text().splitlines(keepends=True)
    kept = [ln for ln in lines if not ln.startswith(f"    {key}:")]
    assert len(kept) == len(lines) - 1, f"{ROOM} has no line '    {key}: ...'"
    path = tmp_path / f"no-{key.replace('_', '-')}.yaml"
    path.write_text("".join(kept))
    return path


def wait_all(started: dict, probe) -> dict:
    """``started``: label -> (executable, Launched). label -> (exit code, or None while it runs, output), once
    every node exited or runs.

    A node publishes heartbeats once it has taken its parameters (nodes/common.py run()): one that beats (or,
    publishing none, logs its TOOK_THE_FILE line) has accepted the file, and waiting longer for it would only
    show it running on.
    """
    beats = probe.collect(String, HEARTBEAT_TOPIC, RELIABLE_QOS)
    pids = {node.proc.pid: label for label, (_, node) in started.items()}
    running = set()

    def settled() -> bool:
        running.update(pids[p] for p in (json.loads(b.data).get("pid") for b in beats) if p in pids)
        running.update(label for label, (exe, node) in started.items()
                       if exe in TOOK_THE_FILE and TOOK_THE_FILE[exe] in node.output())
        return all(label in running or node.proc.poll() is not None for label, (_, node) in started.items())

    try:
        probe.spin_until(settled, WAIT, "every node to exit")
    except AssertionError:
        pass  # those still running are named below
    return {label: (node.proc.poll(), node.output() + ("\n(it runs: it took the file)" if label in running else ""))
            for label, (_, node) in started.items()}


def check_refused(results: dict, key: str, path: Path) -> None:
    """Each node exited 2 with exactly one ``error:`` line, naming the file and the key."""
    wrong = {}
    for name, (code, output) in results.items():
        errors = [ln for ln in output.splitlines() if ln.startswith("error: ")]
        if code != 2 or len(errors) != 1 or not errors[0].startswith(f"error: {path}: parameter '{key}': is missing"):
            wrong[name] = f"exit {code}, error lines {errors}\n{output[-600:]}"
    assert not wrong, "\n".join(f"--- {n}: {why}" for n, why in wrong.items())


def test_required_and_optional_keys_cover_the_fleet_parameters():
    assert set(REQUIRED_PARAMETERS) == {"map_rows", "cell_size", "map_origin", "robots", "starts", "goals", "t_max"}
    assert set(REQUIRED_PARAMETERS) | set(OPTIONAL_DEFAULTS) == set(FLEET_PARAMETERS)


def test_make_params_and_every_shipped_params_file_write_every_fleet_key(tmp_path, capsys):
    from llm_nar_ros.cli import main

    maps = ROOT / "test" / "data" / "maps"
    assert main(["make-params", "--out", str(tmp_path / "paper")]) == 0
    assert main(["make-params", "--out", str(tmp_path / "map"), "--map", str(maps / "random-32-32-10.map"),
                 "--agents", "3"]) == 0
    files = sorted((tmp_path / "paper").glob("*.yaml")) + sorted((tmp_path / "map").glob("*.yaml"))
    files += sorted((ROOT / "params").glob("*.yaml"))
    assert len(files) == 2 * 7 + 1
    for path in files:
        shared = yaml.safe_load(path.read_text())["/**"]["ros__parameters"]
        assert set(FLEET_PARAMETERS) <= set(shared), (path, set(FLEET_PARAMETERS) - set(shared))


@pytest.mark.parametrize("key", ["cell_size", "map_origin"])
def test_every_fleet_node_stops_at_start_up_when_the_params_file_lacks(key, launch, probe, tmp_path):
    path = without(key, tmp_path)
    nodes = fleet_nodes()
    assert {"kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor", "gnn_nar",
            "llm_prompter", "fusion", "bag_record", "fleet_view"} <= set(nodes)
    started = {exe: (exe, launch(exe, *EXTRA_ARGS.get(exe, lambda tmp: ())(tmp_path), params=path)) for exe in nodes}
    check_refused(wait_all(started, probe), key, path)


def test_a_node_stops_at_start_up_without_any_one_required_key(launch, probe, tmp_path):
    # declare_fleet is shared: one node per key is enough to show that no required key has a default.
    files = {key: without(key, tmp_path) for key in REQUIRED_PARAMETERS}
    started = {key: ("dispatcher", launch("dispatcher", params=path, name=f"dispatcher-no-{key}"))
               for key, path in files.items()}
    results = wait_all(started, probe)
    for key, path in files.items():
        check_refused({key: results[key]}, key, path)
