"""The environment of every ROS process a test starts: its own DDS domain, discovery kept on this host.

- ``isolated_env(domain)``: ``os.environ`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (always, whatever the
  caller's shell set) and ``ROS_DOMAIN_ID`` set to ``domain``, or removed where ``domain`` is None (for a script
  that is given ``--domain`` and must not see another one). For bring-ups and scripts (test_graph, test_shutdown).
- ``node_env(domain)``: ``isolated_env(domain)`` plus the install space (``install/``, where the nodes run from,
  not the source tree) on AMENT_PREFIX_PATH and PYTHONPATH, for ``ros2 run llm_nar_ros ...`` and node scripts.

The domain itself comes from ``llm_nar_ros.domains`` through ``support.workers.next_domain`` (this test
process's share of a block, in turn): the ``ros_env`` fixture of ``test/nodes/conftest.py`` does both.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Optional

ROOT = Path(__file__).resolve().parents[2]
PREFIX = ROOT / "install" / "llm_nar_ros"
SITE = PREFIX / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"


def isolated_env(domain: Optional[int]) -> dict:
    """``os.environ`` on ``domain`` (None: no ROS_DOMAIN_ID at all) with discovery limited to this host."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    if domain is None:
        env.pop("ROS_DOMAIN_ID", None)
    else:
        env["ROS_DOMAIN_ID"] = str(domain)
    return env


def node_env(domain: int) -> dict:
    """The environment of an installed node on ``domain``: isolated, the install space only on the paths."""
    env = isolated_env(domain)
    env.update({
        "AMENT_PREFIX_PATH": str(PREFIX),
        "PYTHONPATH": str(SITE),
        "ROS_LOG_DIR": str(ROOT / "log" / "ros"),
        "PYTHONUNBUFFERED": "1",
    })
    env.setdefault("HOME", "/root")
    # tf2_msgs built from vendor/tf2_msgs (no wheel on PyPI) lives in its own prefix of the install space.
    tf2 = ROOT / "install" / "tf2_msgs"
    if tf2.is_dir():
        env["PYTHONPATH"] += f":{tf2 / SITE.relative_to(PREFIX)}"
        env["AMENT_PREFIX_PATH"] += f":{tf2}"
        env["LD_LIBRARY_PATH"] = f"{tf2 / 'lib'}:{env.get('LD_LIBRARY_PATH', '')}".rstrip(":")
    return env
