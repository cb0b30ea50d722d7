"""lacam_nar's guide (the shipped GNN-NAR weights): the GNN-NAR orders PIBT's moves for its share of the budget,
then the search goes on alone."""

from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.core.lacam import LaCAMOptions, solve_lacam
from llm_nar_ros.core.plan import check_plan
from llm_nar_ros.planners.lacam import NarGuide, solve_lacam_nar


def test_the_guide_stops_advising_once_its_budget_is_spent():
    inst = generate_instance(8, 0.1, 6, seed=3)
    guide = NarGuide(inst, None, budget_s=0.0)
    start = [inst.grid.index(s) for s in inst.starts]
    assert guide(start) is None and guide.inferences == 0      # nothing spent yet counts as spent: no advice
    guide = NarGuide(inst, None)
    scores = guide(start)
    assert scores.shape == (6, 5) and guide.inferences == 1 and guide.spent_s > 0
    guide.budget_s = guide.spent_s                              # budget gone: the cache still answers
    assert guide(start) is scores and guide(list(reversed(start))) is None


def test_lacam_nar_is_complete_with_no_guidance_and_with_all_of_it():
    inst = generate_instance(8, 0.1, 6, seed=3)
    options = LaCAMOptions(time_limit_s=2.0, anytime=False)
    none = solve_lacam_nar(inst, options, None, guide_share=0.0)
    full = solve_lacam_nar(inst, options, None, guide_share=1.0)
    assert none.solved and not check_plan(inst, none.paths) and none.stats["nar_inferences"] == 0
    assert full.solved and not check_plan(inst, full.paths) and full.stats["nar_inferences"] > 0
    assert full.stats["guide_budget_s"] == 2.0 and full.stats["guide_s"] <= full.runtime_s


def test_the_first_plan_is_unguided_and_the_cheaper_first_plan_is_refined():
    """The guide never delays the first plan: PIBT's own order finds it, then the guided search may find a
    cheaper one, and the cheaper of the two is what LNS refines."""
    inst = generate_instance(16, 0.1, 40, seed=2)
    plain = solve_lacam(inst, LaCAMOptions(time_limit_s=30.0, anytime=False))
    r = solve_lacam_nar(inst, LaCAMOptions(time_limit_s=30.0, lns_rounds=100, scatter="off"), None,
                        guide_share=1.0)
    st = r.stats
    assert r.solved and not check_plan(inst, r.paths) and st["nar_inferences"] > 0
    assert r.first_soc == st["unguided_soc"] == plain.soc and st["guided_soc"] is not None
    assert st["started_from"] == ("guided" if st["guided_soc"] < st["unguided_soc"] else "unguided")
    assert r.soc <= min(st["unguided_soc"], st["guided_soc"]) and st["lns"]["rounds"] <= 100
    # With the best-of-k searches after them (the default), their cheapest plan starts the LNS if cheaper still.
    r = solve_lacam_nar(inst, LaCAMOptions(time_limit_s=30.0, lns_rounds=100), None, guide_share=1.0)
    st, second = r.stats, r.stats["scatter"]["second_soc"]
    assert r.solved and not check_plan(inst, r.paths) and r.first_soc == plain.soc
    cheapest = min(st["unguided_soc"], st["guided_soc"])
    assert st["started_from"] == ("second search" if second is not None and second < cheapest
                                  else "guided" if st["guided_soc"] < st["unguided_soc"] else "unguided")
    assert r.soc <= min(cheapest, second if second is not None else cheapest)


def test_first_solution_mode_returns_the_guided_searchs_first_plan():
    inst = generate_instance(16, 0.1, 40, seed=2)
    r = solve_lacam_nar(inst, LaCAMOptions(time_limit_s=30.0, anytime=False), None, guide_share=1.0)
    assert r.solved and r.soc == r.first_soc and r.stats["started_from"] == "guided search"
    assert r.stats["nar_inferences"] > 0 and "lns" not in r.stats
