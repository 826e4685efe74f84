"""em.schedule overlap in-process: the E-step on a snapshot beside the next M-step, one iteration
stale, deterministic, resumed exactly. On Ray: tests/ray/test_schedule_ray.py."""

import time

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

from conftest import (CONFIGS, RecordingObserver, Watched, assert_same_e_steps, deadline_s, resume_inline,
                      run_inline, scored_and_trained)


GRID = CONFIGS / "corner_grid.yaml"

OVERLAP = "em.schedule=overlap"


def test_each_m_step_after_the_first_trains_on_the_e_step_before_and_the_first_as_in_sync():
    cfg = C.load(GRID, ["em.iterations=6", OVERLAP])
    names = make_task_set(cfg.tasks).names
    workers = Watched(InlineWorkers(cfg, 4))
    obs = RecordingObserver()
    summary = Driver(cfg, names, workers, obs).run()
    assignments = [a for _, _, _, a in obs.e_steps]
    assert [it for it, _, _ in workers.plans] == list(range(6))
    np.testing.assert_array_equal(workers.plans[0][1], assignments[0])        # iteration 0: as in sync
    for it, trained_on, _ in workers.plans[1:]:
        np.testing.assert_array_equal(trained_on, assignments[it - 1])        # one E-step stale
    assert workers.snapshots == 5                                             # iterations 1-5
    # the E-steps score the policies as the M-step before left them: env steps as in sync's reports
    assert [e[0] for e in obs.e_steps] == list(range(7))
    assert summary["assignment"] == [int(a) for a in assignments[-1]]


def without_wall(summary):
    return {k: v for k, v in summary.items() if k != "wall_time_s"}


def test_overlap_changes_nothing_for_strategies_that_never_reassign():
    # single, per_task and random_fixed train on the same assignment every iteration: only the timing moves
    for strategy in ("single", "per_task", "random_fixed"):
        over = ["em.iterations=5", f"em.strategy={strategy}"]
        sync = run_inline(GRID, *over)
        overlap = run_inline(GRID, *over, OVERLAP)
        assert_same_e_steps(sync[1], overlap[1])
        assert without_wall(sync[0]) == without_wall(overlap[0]), strategy


def test_an_overlapped_em_run_differs_from_sync_and_is_deterministic():
    a = run_inline(GRID, "em.iterations=10", OVERLAP)[1]
    b = run_inline(GRID, "em.iterations=10", OVERLAP)[1]
    sync = run_inline(GRID, "em.iterations=10")[1]
    assert_same_e_steps(a, b)
    # E-step 0 and M-step 0 are as in sync; from E-step 2 on the policies have trained on stale plans
    np.testing.assert_array_equal(a.e_steps[1][2], sync.e_steps[1][2])
    assert any(not np.array_equal(x[2], y[2]) for x, y in zip(a.e_steps[2:], sync.e_steps[2:]))


@pytest.mark.parametrize("over,at", [
    (["em.iterations=8"], 3),
    (["em.assignment=soft", "em.iterations=8"], 4),
    (["em.e_step=racing", "em.eval_episodes=20", "em.iterations=12"], 7),
    (["em.n_policies=auto", "em.max_policies=6", "em.retire_warmup=2", "em.retire_after=2", "em.iterations=12"], 6),
], ids=["hard", "soft", "racing", "auto-n"])
def test_an_overlapped_run_resumes_exactly_from_a_checkpoint(over, at):
    cfg = C.load(GRID, [*over, OVERLAP])
    names = make_task_set(cfg.tasks).names
    n = cfg.em.max_policies if cfg.em.n_policies == "auto" else cfg.em.n_policies
    full = RecordingObserver()
    Driver(cfg, names, InlineWorkers(cfg, n), full).run()
    summary, part = resume_inline(cfg, names, full, at, n)
    assert_same_e_steps(full, part, first=at)
    assert summary["env_steps"] == full.summary["env_steps"] and summary["eval_steps"] == full.summary["eval_steps"]
    assert [(i, [r.env_steps for r in rs]) for i, rs in part.m_steps] == \
           [(i, [r.env_steps for r in rs]) for i, rs in full.m_steps[at:]]


def test_under_auto_n_each_m_step_trains_the_policies_live_after_the_e_step_before():
    from emcluster_dist.em import build_strategy

    over = ["em.n_policies=auto", "em.max_policies=6", "em.retire_warmup=2", "em.retire_after=2", "em.iterations=12",
            OVERLAP]
    cfg = C.load(GRID, over)
    workers = Watched(InlineWorkers(cfg, 6))
    obs = RecordingObserver()
    Driver(cfg, make_task_set(cfg.tasks).names, workers, obs).run()
    scored, trained = scored_and_trained(obs)
    assert len(scored[-1]) < 6                                   # some retired
    returns, assignments = [r for _, _, r, _ in obs.e_steps], [a for _, _, _, a in obs.e_steps]
    for it, _, policies in workers.plans:
        strategy = build_strategy(cfg.em, 12, cfg.seed)
        # iteration 0 as in sync (after E-step 0), then after the E-step before
        strategy.restore(assignments[:max(1, it)], returns[:max(1, it)])
        assert policies == strategy.live_policies(), it
    # a policy that retires at E-step k still trains in M-step k, beside it
    retired_at = next(i for i in range(1, len(scored)) if scored[i] < scored[i - 1]) - 1
    gone = scored[retired_at] - scored[retired_at + 1]
    assert gone <= trained[retired_at]


class Racing(Watched):
    """Concurrent workers whose overlapped calls misbehave at iteration 1: the M-step takes `m_s` seconds,
    the E-step raises `error`."""

    concurrent = True

    def __init__(self, workers, error, m_s):
        super().__init__(workers)
        self.error, self.m_s, self.m_end = error, m_s, None

    def train(self, iteration, plan, policies=None):
        out = super().train(iteration, plan, policies)
        if iteration == 1:
            time.sleep(self.m_s)
            self.m_end = time.perf_counter()
        return out

    def evaluate(self, iteration, pairs, request=None, snapshot=None):
        if iteration == 1 and snapshot is not None:
            raise self.error
        return super().evaluate(iteration, pairs, request, snapshot)


def overlapped_driver(workers):
    cfg = C.load(GRID, ["em.iterations=3", OVERLAP])
    return Driver(cfg, make_task_set(cfg.tasks).names, workers, RecordingObserver())


def test_an_e_step_error_under_overlap_surfaces_once_the_m_step_beside_it_has_ended():
    cfg = C.load(GRID, ["em.iterations=3", OVERLAP])
    workers = Racing(InlineWorkers(cfg, 4), RuntimeError("evaluator broke"), m_s=1.0)
    with pytest.raises(RuntimeError, match="evaluator broke"):
        overlapped_driver(workers).run()
    assert workers.m_end is not None and time.perf_counter() >= workers.m_end


def test_an_interrupted_overlapped_driver_stops_without_waiting_for_its_m_step():
    cfg = C.load(GRID, ["em.iterations=3", OVERLAP])
    workers = Racing(InlineWorkers(cfg, 4), KeyboardInterrupt(), m_s=30.0)
    start = time.perf_counter()
    with pytest.raises(KeyboardInterrupt):
        overlapped_driver(workers).run()
    assert time.perf_counter() - start < deadline_s(10) and workers.m_end is None
