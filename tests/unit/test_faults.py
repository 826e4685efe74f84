"""Failures found in-process: a non-finite reward or observation stops the run naming policy, task and
step, or (faults.on_nonfinite skip) cuts the episode and is counted; and a replay's restore is
waited for in proportion to its rows, never forever. On real Ray: tests/ray/test_faults_ray.py."""

import re

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.types import NonFinite

from conftest import CONFIGS, PENDULUM, nan_envs



def nan_learner(what, mode, envs=1):
    from emcluster_dist.learner import Learner

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, f"faults.on_nonfinite={mode}",
                                              f"runtime.train_envs_per_actor={envs}"])
    return nan_envs(Learner(cfg, 0), 5, what)


# One environment is played without arrays (rollout.TrainPlay's scalar path), several as a batch.
@pytest.mark.parametrize("envs", [1, 2])
@pytest.mark.parametrize("what,shown", [("reward", "reward nan"), ("observation", "observation [inf")])
def test_a_non_finite_reward_or_observation_stops_naming_policy_task_and_step(what, shown, envs):
    with pytest.raises(NonFinite, match=rf"policy 0, M-step of iteration 3, task \d, step 5 of the episode: "
                                        rf"non-finite {re.escape(shown)}"):
        nan_learner(what, "stop", envs).train(3, np.array([0, 0]))


@pytest.mark.parametrize("envs", [1, 2])
def test_skip_mode_cuts_the_episode_learns_nothing_from_it_and_counts_it(envs):
    learner = nan_learner("reward", "skip", envs)
    result = learner.train(0, np.array([0, 0]))
    cut = int(result.metrics["nonfinite_skipped"])
    assert cut > 0 and result.episodes == 0                   # every episode was cut at its 5th step
    assert result.env_steps == 5 * cut                         # the bad step counts against T_M ...
    assert len(learner.replay.service.store) == 4 * cut                # ... but is not learned from
    assert np.isfinite(learner.replay.service.store.rings[0].reward[:4 * cut]).all()


def test_an_evaluation_episode_cut_by_nan_scores_minus_inf_in_skip_mode_and_stops_otherwise():
    from emcluster_dist.evaluator import Evaluator

    for mode in ("stop", "skip"):
        cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, f"faults.on_nonfinite={mode}"])
        ev = nan_envs(Evaluator(cfg), 5)
        state = ev.algo.get_state()
        if mode == "stop":
            with pytest.raises(NonFinite, match=r"E-step of iteration 2, policy 1, task 0, step 5"):
                ev.evaluate(2, 1, state, [0])
        else:
            (r,) = ev.evaluate(2, 1, state, [0])
            assert r.mean_return == -np.inf and r.skipped == r.episodes == 1


def test_a_restore_is_waited_for_in_proportion_to_its_rows_and_never_forever():
    from emcluster_dist.runtime.faults import RESTORE_FLOOR_S, RESTORE_ROWS_PER_S, restore_floor_s

    assert restore_floor_s(None) == restore_floor_s(0) == restore_floor_s(1000) == RESTORE_FLOOR_S
    assert restore_floor_s(50_000_000) == 50_000_000 / RESTORE_ROWS_PER_S == 10_000.0
