"""The E/M loop end to end, in-process (the same Learner and Evaluator classes the Ray actors wrap)."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.em.clusters import is_exact
from emcluster_dist.tasks import make_task_set

from conftest import (CONFIGS, optimal, run_inline_many)


GRID = CONFIGS / "corner_grid.yaml"

CHAIN = CONFIGS / "chain.yaml"


@pytest.mark.slow
def test_corner_grid_em_groups_by_corner_over_ten_seeds_and_beats_single_policy():
    ts = make_task_set(C.load(GRID).tasks)
    *seeds, sp = run_inline_many([(GRID, f"seed={seed}") for seed in range(10)] + [(GRID, "em.strategy=single")])
    exact = sum(is_exact(s["assignment"], ts.true_clusters()) for s in seeds)
    near_optimal = sum((np.array(s["returns"]) >= 0.95 * optimal(ts)).mean() for s in seeds)
    # the runs are deterministic: these are the figures of docs/results.md, exactly
    assert exact == 10
    assert near_optimal / 10 == pytest.approx(0.90)    # share of (seed, task) pairs at >= 95% of optimal
    assert sp["mean_return"] < 0.6 * seeds[0]["mean_return"]          # SP against EM, both seed 0


@pytest.mark.slow
def test_chain_em_separates_left_from_right_goals_in_ten_seeds_of_ten():
    # 100 of the config's 200 iterations: the final clustering holds from E-step 10-32 on in the
    # sweep of docs/results.md, and every task is optimal from then on
    ts = make_task_set(C.load(CHAIN).tasks)
    for summary in run_inline_many([(CHAIN, f"seed={seed}", "em.iterations=100") for seed in range(10)]):
        assert is_exact(summary["assignment"], ts.true_clusters())
        assert (np.array(summary["returns"]) >= 0.95 * optimal(ts)).all()
