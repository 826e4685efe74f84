"""Collectors (runtime.collectors) in-process: rounds of play with pulled weights, whole episodes,
their own streams, non-finite steps, and the config rules. On Ray: tests/ray/test_collector_ray.py."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.collector import Collector
from emcluster_dist.learner import Learner, replay_spec
from emcluster_dist.replay import LocalReplay
from emcluster_dist.types import NonFinite

import conftest
from conftest import CONFIGS, nan_envs


PENDULUM = [*conftest.PENDULUM, "runtime.collectors=1"]

ASSIGNMENT = np.array([0, 0])


def collector(*overrides, index=0):
    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, *overrides])
    c = Collector(cfg, 0, index, None)
    c.replay = LocalReplay(replay_spec(cfg, c.task_set).make())
    return cfg, c


def test_rounds_play_their_steps_carry_the_episode_over_and_the_last_round_finishes_it():
    cfg, c = collector()
    state = c.algo.acting_state()
    a = c.collect(0, ASSIGNMENT, state, 150)
    assert a.steps == 150 and sum(n for _, n in a.task_steps) == 150
    assert len(a.returns) == 1 and not a.finished            # one 100-step episode done, the next half played
    b = c.collect(0, ASSIGNMENT, state, 30)
    assert b.steps == 30 and b.returns == [] and not b.finished
    last = c.collect(0, ASSIGNMENT, state, 0, finish=True)
    assert last.steps == 20 and len(last.returns) == 1 and last.finished
    assert c.collect(0, ASSIGNMENT, state, 0, finish=True).steps == 0    # nothing left in progress
    assert len(c.replay.service.store) == 200


def test_each_collector_plays_its_own_derived_stream_with_the_weights_it_is_given():
    learner = Learner(C.load(CONFIGS / "pendulum.yaml", PENDULUM), 0)
    state = learner.algo.acting_state()
    assert set(state.arrays) == {k for k in learner.get_state().arrays if k.startswith("actor/")}

    def rows(index):
        _, c = collector("algorithm.random_warmup=false", index=index)
        c.collect(4, ASSIGNMENT, state, 120)
        for key, value in state.arrays.items():
            np.testing.assert_array_equal(c.algo.actor.state_dict()[key.split("/", 1)[1]].numpy(), value)
        ring = c.replay.service.store.rings[0]
        return ring.obs[:120].copy(), ring.action[:120].copy()

    first, again, other = rows(0), rows(0), rows(1)
    np.testing.assert_array_equal(first[0], again[0])
    np.testing.assert_array_equal(first[1], again[1])
    assert not np.array_equal(first[0], other[0])


def test_a_non_finite_step_in_a_collector_stops_naming_it_or_is_skipped_and_counted():
    _, c = collector()
    nan_envs(c, 5)
    with pytest.raises(NonFinite, match=r"policy 0, M-step of iteration 2, collector 0, task \d, step 5 of the "
                                        r"episode: non-finite reward nan"):
        c.collect(2, ASSIGNMENT, c.algo.acting_state(), 50)
    _, c = collector("faults.on_nonfinite=skip")
    nan_envs(c, 5)
    got = c.collect(0, ASSIGNMENT, c.algo.acting_state(), 50)
    assert got.steps == 50 and got.skipped == 10 and got.returns == []
    assert len(c.replay.service.store) == 40 and np.isfinite(c.replay.service.store.rings[0].reward[:40]).all()


def test_collectors_need_a_replay_actor_and_gpus_need_collectors():
    with pytest.raises(C.ConfigError, match="runtime.collectors: collectors feed a replay actor"):
        C.from_dict({"runtime": {"collectors": 1}})                       # tabular_q
    with pytest.raises(C.ConfigError, match="runtime.collectors: collectors feed a replay actor"):
        C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "replay.actor=false"])
    with pytest.raises(C.ConfigError, match="runtime.collector_gpus: set runtime.collectors too"):
        C.load(CONFIGS / "pendulum.yaml", ["runtime.collector_gpus=0.5"])
    with pytest.raises(C.ConfigError, match="runtime.collector_gpus: above 1 it must be a whole number"):
        C.load(CONFIGS / "pendulum.yaml", [*PENDULUM, "runtime.collector_gpus=1.5"])


