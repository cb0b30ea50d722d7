"""lacam_nar's guide (the shipped GNN-NAR weights): the GNN-NAR orders PIBT's moves for its share of the budget,
then the search goes on alone."""

from llm_nar_ros.core.instance import generate_instance
from llm_nar_ros.core.lacam import LaCAMOptions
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
