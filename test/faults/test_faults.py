"""Faults on the real graph (scripts/bringup.sh, real processes over real DDS), one test per fault.

Each runs llm_nar_ros.eval.faults: a bring-up of the room with the expert planner, the fault injected mid-
episode, then the checks every fault must pass: the exit code the README gives for it, no executed collision,
no robot outside the map plus the geofence margin, every robot stopped within 1 s (graph clock) where the fault
must stop the fleet, the fault named in an event, the episode's log kept. The faults that leave the episode
going (``SHARED``) are injected one step apart into one bring-up, each judged on the events after it.
bench/faults.py prints the table.
"""

import itertools

import pytest

from llm_nar_ros.domains import BLOCKS, domain
from llm_nar_ros.eval.faults import SCENARIOS, SHARED, run_fault, run_faults
from support.workers import worker_slots

# The tests-faults block of llm_nar_ros.domains (this process's share of it under pytest-xdist): the shared
# bring-up first, then one per fault in turn.
_slots = worker_slots(BLOCKS["tests-faults"][1])
_domains = itertools.cycle(_slots[1:] or _slots)   # one slot (many workers): the faults in turn on it
_shared: dict = {}


def _result(fault, tmp_path_factory):
    if fault in SHARED:
        if not _shared:
            _shared.update(run_faults(list(SHARED), tmp_path_factory.mktemp("shared"),
                                      domain("tests-faults", _slots[0])))
        return _shared[fault], None
    work = tmp_path_factory.mktemp(fault)
    return run_fault(fault, work, domain("tests-faults", next(_domains))), work


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_fault(fault, tmp_path_factory):
    result, work = _result(fault, tmp_path_factory)
    failed = [name for name, ok in result.checks.items() if not ok]
    logs = work / "logs" if work is not None else None
    tails = "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-8:])
                    for f in sorted(logs.glob("*.log"))) if logs is not None and logs.is_dir() else ""
    assert not failed, f"{fault}: failed {failed}: {result.row()}{tails}"
