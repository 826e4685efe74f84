"""Exact by default (docs/fault-tolerance.md, "Replay on disk"): the defaults that make a resume
reproduce the uninterrupted run, the warm-up begun again where a replay was lost, and the records
of how a run was made (summary.json, `emcluster analyse`). The kill -9 resumes of the shipped
off-policy configs on Ray: tests/full/test_resume_variants.py and tests/ray/test_faults_ray.py."""

import io
import json

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.config import ConfigError
from emcluster_dist.config.rules import inexact_resume

from conftest import CONFIGS, PENDULUM


def test_replay_persistence_and_fixed_collectors_are_the_defaults_wherever_there_is_a_replay():
    for name in ("pendulum.yaml", "walker_stock.yaml", "bipedal_legs.yaml", "atari12.yaml", "atari_smoke.yaml",
                 "minatar_smoke.yaml"):
        cfg = C.load(CONFIGS / name, [])
        assert cfg.replay.persist is True, name
        assert cfg.runtime.collector_order == "fixed", name
        assert inexact_resume(cfg) == [], name
    # saved resolved: config.yaml says which
    assert C.to_dict(C.load(CONFIGS / "pendulum.yaml", []))["replay"]["persist"] is True
    # no replay, or none in an actor to write it: off, and said so where there is a replay
    assert C.load(CONFIGS / "corner_grid.yaml", []).replay.persist is False
    assert inexact_resume(C.load(CONFIGS / "corner_grid.yaml", [])) == []
    local = C.load(CONFIGS / "pendulum.yaml", ["replay.actor=false"])
    assert local.replay.persist is False and inexact_resume(local) == [
        "replay.persist is off (a resumed or replaced replay starts empty and warms up again)"]
    arrival = C.load(CONFIGS / "atari_smoke.yaml", ["runtime.collector_order=arrival"])
    assert inexact_resume(arrival) == ["runtime.collector_order is arrival (collectors' rounds meet the updates "
                                       "as timing has it)"]
    with pytest.raises(ConfigError, match=r"^replay.persist: needs replay.actor"):
        C.load(CONFIGS / "pendulum.yaml", ["replay.actor=false", "replay.persist=true"])
    # without collectors the order has no effect (a config.yaml saved before fixed was the default says
    # arrival, and must still load: a resume, analyse, eval)
    assert inexact_resume(C.load(CONFIGS / "pendulum.yaml", ["runtime.collector_order=arrival"])) == []


def _learner(config, overrides):
    from emcluster_dist.learner import Learner

    return Learner(C.load(CONFIGS / config, [*overrides, "replay.actor=false", "runtime.collectors=0"]), 0)


@pytest.mark.parametrize("config,overrides,warmup", [
    ("pendulum.yaml", [*PENDULUM, "em.n_policies=1"], 200),
    ("minatar_smoke.yaml", ["tasks.games=[breakout]", "em.n_policies=1", "em.steps_per_m_step=300",
                            "algorithm.min_replay=100", "algorithm.buffer_capacity=1000"], 100),
], ids=["td3", "iqn"])
def test_a_policy_that_finds_its_replay_empty_warms_up_again_as_a_fresh_one(config, overrides, warmup):
    """A learner restored from a state but not its replay (a resume with replay.persist off) plays its
    warm-up again, with no updates, and says so in its result; one whose replay holds its rows does not."""
    plan = np.array([0])
    first = _learner(config, overrides)
    fresh = first.train(0, plan)
    assert fresh.warmed_again == 0 and fresh.metrics["updates"] > 0      # 300 steps, past the warm-up
    state = first.get_state()
    assert state.counters["warm_from"] == 0

    kept = first.train(1, plan)                    # its replay kept: no new warm-up, updates every step
    assert kept.warmed_again == 0

    lost = _learner(config, overrides)
    lost.set_state(state)
    assert lost.replay.size() == 0
    again = lost.train(1, plan)
    assert again.warmed_again == warmup
    began = state.counters["env_steps"]           # T_M, or past it where the last episode ran on
    assert lost.algo.warm_from == began and lost.get_state().counters["warm_from"] == began
    # the warm-up's steps made no update: only the steps after it did
    assert again.metrics["updates"] < kept.metrics["updates"]
    if config == "pendulum.yaml":                  # TD3: one update per step once warm
        assert again.metrics["updates"] == 300 - warmup
    # the counter comes back from a checkpoint, so a resume inside the new warm-up goes on with it
    restored = _learner(config, overrides)
    restored.set_state(lost.get_state())
    assert restored.algo.warm_from == began


def test_iqn_acts_at_random_again_while_its_new_warm_up_lasts():
    learner = _learner("minatar_smoke.yaml", ["tasks.games=[breakout]", "em.n_policies=1",
                                              "algorithm.min_replay=100"])
    algo = learner.algo
    algo.env_steps = 5000                          # past min_replay and the epsilon decay
    assert algo.epsilon() == pytest.approx(algo.cfg.epsilon_end)
    algo.warm_again()
    assert algo.epsilon() == algo.cfg.epsilon_start and algo.on_env_step() == 0
    algo.env_steps += 100
    assert algo.epsilon() == pytest.approx(algo.cfg.epsilon_end)


def _train(config, overrides, run_dir, resume):
    from emcluster_dist.em.rules import policies_of
    from emcluster_dist.runner import load_config, train
    from emcluster_dist.runtime.inline import InlineWorkers

    cfg, task_set = load_config(str(CONFIGS / config), overrides)
    return train(cfg, task_set, run_dir, resume, io.StringIO(),
                 workers=InlineWorkers(cfg, policies_of(cfg.em, len(task_set.names))))


def test_the_summary_says_whether_the_run_was_resumed_and_whether_exactly(tmp_path, capsys):
    from emcluster_dist.analyse import how_made

    # tabular: a resume is exact
    grid = ["em.iterations=2"]
    _train("corner_grid.yaml", grid, tmp_path / "grid", False)
    whole = json.loads((tmp_path / "grid" / "summary.json").read_text())
    assert whole["exact"] is True and whole["resumes"] == [] and whole["warmed_again"] == []
    (tmp_path / "grid" / "summary.json").unlink()
    resumed = _train("corner_grid.yaml", ["em.iterations=3"], tmp_path / "grid", True)
    assert resumed["exact"] is True and resumed["resumes"] == [{"iteration": 2, "exact": True, "why": ""}]
    cfg = C.load(CONFIGS / "corner_grid.yaml", [])
    assert how_made(whole, cfg) == "whole" and how_made(resumed, cfg) == "resumed"

    # TD3 with its replay in the learner (replay.persist off): said at the start, the resume is not
    # exact, and each policy that found its replay empty warmed up again, said and recorded
    td3 = [*PENDULUM, "replay.actor=false", "em.iterations=2"]
    _train("pendulum.yaml", td3, tmp_path / "td3", False)
    err = capsys.readouterr().err
    assert ("warning: a resume of this run will not reproduce it uninterrupted: replay.persist is off (a resumed "
            "or replaced replay starts empty and warms up again)") in err
    (tmp_path / "td3" / "summary.json").unlink()
    summary = _train("pendulum.yaml", [*td3[:-1], "em.iterations=3"], tmp_path / "td3", True)
    err = capsys.readouterr().err
    assert summary["exact"] is False
    assert summary["resumes"] == [{"iteration": 2, "exact": False, "why": "replay.persist is off (a resumed or "
                                   "replaced replay starts empty and warms up again)"}]
    assert summary["warmed_again"] == [{"policy": p, "iteration": 2, "steps": 200} for p in (0, 1)]
    assert ("warning: policy 0 found its replay empty at the M-step of iteration 2 (replay.persist is off): it "
            "warmed up again for 200 steps, so this run is not the uninterrupted one (summary.json: "
            "warmed_again)") in err.splitlines()
    assert how_made(summary, C.load(CONFIGS / "pendulum.yaml", td3)) == "INEXACT"
    # runs from before these records: what their config would have made of a resume
    old = {k: v for k, v in summary.items() if k not in ("exact", "resumes", "warmed_again")}
    assert how_made(old, C.load(CONFIGS / "pendulum.yaml", td3)) == "?"
    assert how_made(old, C.load(CONFIGS / "pendulum.yaml", [])) == "config"
