"""Faults on the real graph (scripts/bringup.sh, real processes over real DDS), one test per fault.

Each runs llm_nar_ros.eval.faults: a bring-up of the room with the expert planner, the fault injected mid-
episode, a RunRecord of what came of it, and the fault's verdict on that record: the exit code and episode
reason the README gives for it, the events that name it (the killed node by name, node_back and episode_resumed
where the README promises a resume, forged_state from grid_state within 1 graph second of a forged state), no
executed collision, no robot outside the map plus the geofence margin, every robot stopped within 1 s (graph
clock) where the fault must stop the fleet, the episode's log kept. The faults after which the episode goes on
(``GROUPS``: the ten forged states; the big message, the forged finish and the second graph; the killed and
restarted nodes) are injected one after another into one bring-up per group, each judged on its own window.
Last, the mutation check: every verdict is applied to the records of every other fault of this session and must
reject each one (``ALIKE`` excepted: faults whose records cannot differ). bench/faults.py prints the table.
"""

import itertools

import pytest

from llm_nar_ros.domains import BLOCKS, domain
from llm_nar_ros.eval.faults import SCENARIOS, alike, group_of, judge, row, run_faults
from support.workers import worker_slots

# The tests-faults block of llm_nar_ros.domains (this process's share of it under pytest-xdist), one domain
# per bring-up in turn.
_domains = itertools.cycle(worker_slots(BLOCKS["tests-faults"][1]))
_done: dict = {}     # fault -> (record, work directory) of the bring-ups run so far


def _result(fault, tmp_path_factory):
    if fault not in _done:
        group = list(group_of(fault))
        work = tmp_path_factory.mktemp(fault if len(group) == 1 else "shared")
        for name, record in run_faults(group, work, domain("tests-faults", next(_domains))).items():
            _done[name] = (record, work)
    return _done[fault]


@pytest.mark.slow
@pytest.mark.parametrize("fault", list(SCENARIOS))
def test_fault(fault, tmp_path_factory):
    record, work = _result(fault, tmp_path_factory)
    failed = [name for name, ok in judge(fault, record).items() if not ok]
    logs = work / "logs"
    tails = "".join(f"\n--- {f.name} ---\n" + "\n".join(f.read_text().splitlines()[-8:])
                    for f in sorted(logs.glob("*.log"))) if logs.is_dir() else ""
    assert not failed, f"{fault}: failed {failed}: {row(record)}\nevents: {record.events}{tails}"


@pytest.mark.slow
def test_verdicts_reject_other_faults(tmp_path_factory):
    """Each fault's verdict on the record of every other fault of this session (the same bring-up's included:
    they share its exit code and metrics, so only what each window shows can tell them apart): a verdict that
    passes on the wrong fault is a bug. ALIKE (eval/faults.py) names the faults whose records cannot differ: the
    ten forged states (one promise whatever was forged), SIGINT and SIGTERM to bring-up (one trap, exit 130)."""
    records = {name: _result(name, tmp_path_factory)[0] for name in SCENARIOS}
    accepted = [f"{verdict}'s verdict accepts the record of {other}" for verdict in SCENARIOS
                for other, record in records.items()
                if other != verdict and not alike(verdict, other) and all(judge(verdict, record).values())]
    assert not accepted, "\n".join(accepted)
