"""Ray runs equal in-process runs, on one set of corner-grid workers shared by the module's tests
(grid_pool: the whole shared local Ray while they run; its tests go to one xdist worker together,
conftest.PINNED, so it is made once and let go before the next module's tests start workers of
their own): any evaluator count, and soft assignments. Automatic n and racing: tests/ray/test_ray.py."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, RecordingObserver, assert_same_e_steps, inline_baseline, ray_workers

GRID = CONFIGS / "corner_grid.yaml"


@pytest.fixture(scope="module")
def grid_pool(ray_local):
    """One set of corner-grid workers (4 learners, 3 evaluators: the whole shared Ray) for the tests
    that compare Ray runs with in-process ones, and the learners' first states: `on_pool` resets the
    learners to them and plays a run on as many of the evaluators as asked (as `bench estep` swaps
    its evaluator pools)."""
    workers = ray_workers(C.load(GRID, ["runtime.evaluators=3"]), 4)
    yield workers, workers.get_states()
    workers.close()


def on_pool(grid_pool, cfg, evaluators: int) -> RecordingObserver:
    """A whole run of `cfg` on the shared workers, from their first states, its E-steps on `evaluators`
    of the pool's evaluators (the work items are split for that many, as a run with
    runtime.evaluators=`evaluators` splits them)."""
    from emcluster_dist.runtime.pool import ActorPool

    workers, first = grid_pool
    workers.set_states(first)
    workers.pool = ActorPool(workers.evaluators[:evaluators])
    observer = RecordingObserver()
    Driver(cfg, make_task_set(cfg.tasks).names, workers, observer).run()
    return observer


@pytest.mark.slow
def test_ray_run_equals_in_process_run_for_any_evaluator_count(grid_pool):
    inline = inline_baseline(GRID, "em.iterations=6")
    for evaluators in (1, 2, 3):
        cfg_n = C.load(GRID, ["em.iterations=6", f"runtime.evaluators={evaluators}"])
        assert_same_e_steps(inline, on_pool(grid_pool, cfg_n, evaluators))


def test_soft_assignments_on_ray_equal_the_in_process_run(grid_pool):
    """The soft plan (a matrix of task probabilities) travels to the learner actors as the assignment does."""
    over = ["em.iterations=3", "em.assignment=soft"]
    inline = inline_baseline(GRID, *over)
    on_ray = on_pool(grid_pool, C.load(GRID, over), 1)
    assert_same_e_steps(inline, on_ray, assignments=False)
    for (_, a), (_, b) in zip(inline.weights, on_ray.weights, strict=True):
        np.testing.assert_array_equal(a, b)


def test_a_growing_run_on_ray_equals_the_in_process_run(grid_pool):
    """em.n_policies grow on the pool's 4 learners (max_policies 3, one slot more for a trial): the
    children's copies are made on the learner actors, and a trial's plan (task sets, shares of T_M)
    travels to them, so the tree and every E-step are the in-process run's."""
    over = ["em.iterations=24", "em.n_policies=grow", "em.max_policies=3"]
    inline = inline_baseline(GRID, *over)
    on_ray = on_pool(grid_pool, C.load(GRID, over), 3)
    assert_same_e_steps(inline, on_ray)
    assert on_ray.splits == inline.splits and {"split", "kept", "undone"} <= {e.kind for e in on_ray.splits}
