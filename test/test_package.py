"""The package as ROS users meet it: package.xml, the colcon install space and `ros2 run` resolution."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from support.ros_env import PREFIX, ROOT, SITE, node_env
from support.workers import next_domain


def _env() -> dict:
    """The install space only, on this test process's next domain of tests-nodes with localhost discovery (the
    nodes started here join no other test's graph)."""
    if not (PREFIX / "share/ament_index/resource_index/packages/llm_nar_ros").is_file():
        pytest.fail(f"{PREFIX} has no ament index marker: run `make build` first")
    return node_env(next_domain("tests-nodes"))


def _ros2_run(*args: str, cwd: Path = Path("/"), wait: bool = True, **env):
    """``ros2 run ARGS`` with the install space only, finished (CompletedProcess) or started (Popen, wait=False);
    ``env``: more environment variables. Run from / so that nothing can import the source tree instead of the
    installed package."""
    cmd, kw = [str(ROOT / "scripts/bin/ros2"), "run", *args], dict(env={**_env(), **env}, cwd=cwd, text=True)
    if not wait:
        return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, **kw)
    return subprocess.run(cmd, capture_output=True, timeout=120, **kw)


# Top-level import -> rosdep key (an apt key where rosdep has one, else its -pip key).
ROSDEP_KEYS = {
    "rclpy": "rclpy", "builtin_interfaces": "builtin_interfaces", "geometry_msgs": "geometry_msgs",
    "rcl_interfaces": "rcl_interfaces", "rosgraph_msgs": "rosgraph_msgs", "std_msgs": "std_msgs",
    "visualization_msgs": "visualization_msgs", "tf2_msgs": "tf2_msgs", "nav_msgs": "nav_msgs",
    "httpx": "python3-httpx", "jsonschema": "python3-jsonschema", "matplotlib": "python3-matplotlib",
    "numpy": "python3-numpy", "peft": "python3-peft-pip",
    "rosbags": "python3-rosbags-pip", "scipy": "python3-scipy", "torch": "python3-torch",
    "tqdm": "python3-tqdm",
    "transformers": "python3-transformers-pip", "yaml": "python3-yaml",
    "mcap": "mcap-ros2-support", "mcap_ros2": "mcap-ros2-support", "catkin_pkg": "python3-catkin-pkg",
    "hypothesis": "python3-hypothesis", "pytest": "python3-pytest", "PIL": "python3-pil",
    "distributed": "python3-distributed", "psutil": "python3-psutil", "networkx": "python3-networkx",
}


def _third_party_imports(*dirs: str) -> set[str]:
    import ast

    found, local = set(), set()
    for d in dirs:
        local |= {p.stem for p in (ROOT / d).rglob("*.py")} | {p.name for p in (ROOT / d).rglob("*") if p.is_dir()}
        for path in (ROOT / d).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module]
                else:
                    continue
                found |= {n.split(".")[0] for n in names}
    return {n for n in found - local if n not in sys.stdlib_module_names and n != "llm_nar_ros"
            and not n.startswith("_")}


def test_package_xml_declares_exactly_what_the_code_imports():
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(ROOT / "package.xml"))
    assert pkg.package_format == 3
    assert pkg.name == "llm_nar_ros"
    assert pkg.get_build_type() == "ament_python"
    code = _third_party_imports("llm_nar_ros")
    tests = _third_party_imports("test", "bench") - code
    unknown = (code | tests) - set(ROSDEP_KEYS)
    assert not unknown, f"imports without a rosdep key in ROSDEP_KEYS: {sorted(unknown)}"
    assert {d.name for d in pkg.exec_depends} == {ROSDEP_KEYS[n] for n in code}
    assert {d.name for d in pkg.test_depends} == {ROSDEP_KEYS[n] for n in tests} - {ROSDEP_KEYS[n] for n in code}


def test_install_space_has_the_ros2_run_layout():
    assert (PREFIX / "share/llm_nar_ros/package.xml").is_file()
    exe = PREFIX / "lib/llm_nar_ros/llm-nar"
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert (PREFIX / "share/llm_nar_ros/msg_schemas/solve_result.schema.json").is_file()


def test_ros2_run_resolves_the_installed_cli():
    # PYTHONVERBOSE: the interpreter names the file of every module it loads (on stderr), so the run shows
    # which copy of the package it imported.
    proc = _ros2_run("llm_nar_ros", "llm-nar", "solve", "--random", "8", "--agents", "3", "--seed", "1", "--json",
                     PYTHONVERBOSE="1")
    assert proc.returncode == 0, proc.stderr[-3000:]
    out = json.loads(proc.stdout)
    assert out["solved"] is True and out["agents"] == 3 and out["seed"] == 1
    # It ran the installed copy under install/, not the source tree.
    loaded = set(re.findall(r"(/\S+)/llm_nar_ros/(?:__pycache__/)?cli(?:\.cpython-\d+)?\.pyc?\b", proc.stderr))
    assert loaded == {str(SITE)}, loaded
    assert f"{ROOT}/llm_nar_ros/" not in proc.stderr


def test_ros2_run_reports_unknown_package_and_executable():
    proc = _ros2_run("no_such_pkg", "llm-nar")
    assert proc.returncode == 1 and "Package 'no_such_pkg' not found" in proc.stderr
    proc = _ros2_run("llm_nar_ros", "no-such-exe")
    assert proc.returncode == 1 and "No executable found" in proc.stderr


def test_cli_bad_input_exits_2_through_ros2_run(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 2\nmap\n..\n.X\n")
    scen = tmp_path / "bad.scen"
    scen.write_text("version 1\n0\tbad.map\t2\t2\t0\t0\t1\t0\t1\n")
    proc = _ros2_run("llm_nar_ros", "llm-nar", "solve", "--map", str(bad), "--scen", str(scen), "--agents", "1")
    assert proc.returncode == 2
    assert "error:" in proc.stderr and "bad.map:6" in proc.stderr and "'X'" in proc.stderr


def test_pure_layers_import_neither_ros_nor_torch():
    pattern = re.compile(r"^\s*(import|from)\s+(rclpy|torch|[a-z_]+_msgs)\b", re.M)
    offenders = [str(p.relative_to(ROOT)) for p in (ROOT / "llm_nar_ros/core").rglob("*.py")
                 if pattern.search(p.read_text())]
    assert offenders == []


def test_requirements_are_pinned_and_ros_comes_from_jazzy_wheels():
    lines = [ln.split("#")[0].strip() for ln in (ROOT / "requirements.txt").read_text().splitlines()]
    reqs = [ln for ln in lines if ln]
    assert reqs and all("==" in r for r in reqs), [r for r in reqs if "==" not in r]
    names = [r.split("==")[0] for r in reqs]
    assert "torch" in names and "torch==2.13.0" in reqs
    assert not [n for n in names if n.startswith("ros-") and not n.startswith("ros-jazzy-")]


NODES = ("kinematic_sim", "mocap", "grid_state", "dispatcher", "expert", "episode_monitor", "gnn_nar",
         "llm_prompter", "fusion", "bag_record", "bag_play", "fleet_probe", "fleet_view", "lifelong_planner",
         "task_manager")


def test_every_entry_point_is_installed_where_ros2_run_looks():
    setup = (ROOT / "setup.py").read_text()
    names = re.findall(r'"([a-z_-]+) = llm_nar_ros\.', setup)
    assert set(NODES) | {"llm-nar"} <= set(names)
    env = _env()
    for name in names:
        # The same lookup as `ros2 run`: the package's marker on AMENT_PREFIX_PATH, then <prefix>/lib/<pkg>.
        prefixes = [Path(p) for p in env["AMENT_PREFIX_PATH"].split(":") if p]
        prefix = next(p for p in prefixes if (p / "share/ament_index/resource_index/packages/llm_nar_ros").is_file())
        exe = prefix / "lib" / "llm_nar_ros" / name
        assert exe.is_file() and os.access(exe, os.X_OK), name
        assert exe.read_text().startswith("#!"), name


def test_every_node_without_params_stops_with_an_error_naming_a_parameter():
    # A node started without a params file stops at start-up with a ConfigError naming a parameter. All at
    # once: each is a process start (the torch nodes seconds of it) that waits for nothing.
    procs = {name: _ros2_run("llm_nar_ros", name, "--ros-args", "-p", "map_rows:=['..']", wait=False)
             for name in NODES}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=300)
        assert proc.returncode == 2, (name, out, err)
        assert "error:" in err and "parameter '" in err, (name, err)


def _sourced(command: str, path: str = "/usr/bin:/bin") -> subprocess.CompletedProcess:
    """``command`` in a bash that sourced scripts/env.sh from a bare environment (PATH=``path``)."""
    env = {"PATH": path, "HOME": os.environ.get("HOME", "/root")}
    return subprocess.run(["bash", "-c", f'source "{ROOT}/scripts/env.sh" && {command}'], env=env, cwd="/",
                          capture_output=True, text=True, timeout=120)


def test_env_sh_never_shadows_a_ros2_already_on_path(tmp_path):
    real = tmp_path / "ros2"
    real.write_text("#!/bin/sh\necho the real one\n")
    real.chmod(0o755)
    assert _sourced("command -v ros2", f"{tmp_path}:/usr/bin:/bin").stdout.strip() == str(real)
    # With none on PATH, the stand-in is used.
    assert _sourced("command -v ros2").stdout.strip() == str(ROOT / "scripts/bin/ros2")


def test_env_sh_puts_only_the_cli_on_path_and_the_wheels_in_the_ament_index():
    proc = _sourced("command -v llm-nar; command -v mocap expert fusion || echo no-nodes; "
                    "echo $AMENT_PREFIX_PATH; python -c \"from ament_index_python.packages import "
                    "get_package_share_directory as share, get_packages_with_prefixes as pkgs; "
                    "print(share('std_msgs')); print(len(pkgs()))\"")
    assert proc.returncode == 0, proc.stderr
    cli, nodes, prefixes, std_msgs, count = proc.stdout.strip().splitlines()
    assert cli.endswith("/llm-nar") and nodes == "no-nodes"
    assert prefixes.split(":").count(str(PREFIX)) == 1
    # What `ros2 interface show std_msgs/msg/String` reads, and more packages than the install space alone.
    assert (Path(std_msgs) / "msg" / "String.msg").is_file()
    assert int(count) > 20
