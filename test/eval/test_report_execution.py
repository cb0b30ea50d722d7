"""The report's execution section, graph part: per case, TPG's and lockstep's loss to the delays and their ratio,
a run that did not finish named by its reason."""

from llm_nar_ros.eval.report.execution import graph_cell, graph_targets


def row(case, execution, delays, **kw):
    return {"case": case, "execution": execution, "delays": delays, **kw}


def test_graph_targets_compare_each_execution_with_its_run_without_delays():
    graph = [row("oneshot-128", "tpg", "0", makespan_s=200.0, ok=True, reason="all_at_goal"),
             row("oneshot-128", "tpg", "0.02,2,10", makespan_s=230.0, ok=True, reason="all_at_goal"),
             row("oneshot-128", "lockstep", "0", makespan_s=None, graph_s=150.0, ok=True, reason="all_at_goal"),
             row("oneshot-128", "lockstep", "0.02,2,10", makespan_s=None, ok=False, reason="robot_timeout",
                 graph_s=173.2),
             row("lifelong-150", "tpg", "0", tasks_per_minute=8.0),
             row("lifelong-150", "tpg", "0.02,2,10", tasks_per_minute=7.0),
             row("lifelong-150", "lockstep", "0", tasks_per_minute=2.0),
             row("lifelong-150", "lockstep", "0.02,2,10", tasks_per_minute=0.5)]
    lines = graph_targets(graph)
    assert lines == [
        "- lifelong-150: tpg loses +12% against no delays, lockstep loses +75% against no delays, "
        "tpg x14.00 lockstep at p = 0.02",
        "- oneshot-128: tpg loses +15% against no delays, lockstep at p = 0.02 ended by robot_timeout after 173.2 "
        "graph s"]
    # lockstep home at p = 0.02 too: its graph_s is its makespan
    graph[3] = row("oneshot-128", "lockstep", "0.02,2,10", makespan_s=None, ok=True, reason="all_at_goal",
                   graph_s=460.0)
    assert graph_targets(graph)[1] == ("- oneshot-128: tpg loses +15% against no delays, lockstep loses +207% against "
                                       "no delays, tpg x2.00 lockstep at p = 0.02")


def test_a_one_shot_run_that_failed_has_no_makespan_to_compare():
    graph = [row("oneshot-128", "tpg", "0", makespan_s=200.0, ok=True, reason="all_at_goal"),
             row("oneshot-128", "tpg", "0.02,2,10", makespan_s=384.0, ok=False, reason="robot_timeout", graph_s=20.8)]
    assert graph_targets(graph) == ["- oneshot-128: tpg at p = 0.02 ended by robot_timeout after 20.8 graph s"]
    assert graph_cell({"idle_per_move_s": {"mean": 0.09, "p50": 0.0, "p95": 0.41, "samples": 9}},
                      "idle_per_move_s") == "0.09 / 0.41"
    assert graph_cell({}, "windows") == ""


def offline(execution, delays, seed, makespan):
    return {"kind": "one-shot", "map": "warehouse", "robots": 128, "planner": "lacam", "execution": execution,
            "delays": delays, "seed": seed, "makespan": makespan}


def solo(delays, seed, tpg0, floor):
    return {"kind": "one-shot", "map": "warehouse", "robots": 128, "planner": "lacam", "delays": delays,
            "seed": seed, "tpg0_makespan": tpg0, "max_moves": tpg0 - 5, "floor_makespan": floor}


def test_the_floor_is_set_against_tpg_without_delays_beside_the_measured_loss():
    from llm_nar_ros.eval.report.execution import floor_lines, targets

    rows = [offline("tpg", "0", 0, 200), offline("tpg", "0", 1, 100), offline("tpg", "0.02,2,10", 0, 260),
            offline("tpg", "0.02,2,10", 1, 130), offline("lockstep", "0", 0, 150), offline("lockstep", "0", 1, 90),
            offline("lockstep", "0.02,2,10", 0, 600), offline("lockstep", "0.02,2,10", 1, 300)]
    floor = [solo("0.02,2,10", 0, 200, 236), solo("0.02,2,10", 1, 100, 109)]
    assert floor_lines(floor, rows) == ["- warehouse 128 robots, lacam, delays 0.02,2,10: floor +15% (2 seeds), "
                                        "TPG +30%"]
    line, = targets(rows, floor)
    assert "loss +30% (misses <= 15%)" in line and "floor +15% (under 15%" in line, line
    assert "floor" not in targets(rows)[0]
