"""Faults on the real graph (scripts/bringup.sh, real processes over real DDS), one test per fault.

Each runs llm_nar_ros.eval.faults: a bring-up of the room with the expert planner, the fault injected mid-
episode, then the checks every fault must pass: the exit code the README gives for it, no executed collision,
no robot outside the map plus the geofence margin, every robot stopped within 1 s (graph clock) where the fault
must stop the fleet, the fault named in an event, the episode's log kept. The faults after which the episode goes
on (``GROUPS``: the forged messages and the second graph; the killed and restarted nodes) are injected one step
apart into one bring-up per group, each judged on what came after it. bench/faults.py prints the table.
"""

import itertools

import pytest

from llm_nar_ros.domains import BLOCKS, domain
from llm_nar_ros.eval.faults import SCENARIOS, group_of, run_faults
from support.workers import worker_slots

# The tests-faults block of llm_nar_ros.domains (this process's share of it under pytest-xdist), one domain
# per bring-up in turn.
_domains = itertools.cycle(worker_slots(BLOCKS["tests-faults"][1]))
_done: dict = {}     # fault -> (result, work directory) of the bring-ups run so far


def _result(fault, tmp_path_factory):
    if fault not in _done:
        group = list(group_of(fault))
        work = tmp_path_factory.mktemp(fault if len(group) == 1 else "shared")
        for name, res in run_faults(group, work, domain("tests-faults", next(_domains))).items():
            _done[name] = (res, work)
    return _done[fault]


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_fault(fault, tmp_path_factory):
    result, work = _result(fault, tmp_path_factory)
    failed = [name for name, ok in result.checks.items() if not ok]
    logs = work / "logs"
    tails = "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-8:])
                    for f in sorted(logs.glob("*.log"))) if logs.is_dir() else ""
    assert not failed, f"{fault}: failed {failed}: {result.row()}{tails}"
