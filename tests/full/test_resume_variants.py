"""The kill -9 resume variants beyond the gate's (tests/system/test_resume_e2e.py): the shipped
off-policy configs as they are (no replay or collector setting given: the replay on disk and collectors
in fixed order by default) on TD3 and on IQN's Atari path with its collector, tabular Q killed while
an E-step and an M-step run at once, and growing runs (em.n_policies grow) of tabular Q and of TD3."""

import pytest

from conftest import CONFIGS, PENDULUM, kill_9_and_resume


GRID = CONFIGS / "corner_grid.yaml"

# One policy on both pendulums, the config's own replay settings: a learner and its replay actor
TD3_DEFAULTS = [f"--set={kv}" for kv in (*PENDULUM, "em.n_policies=1", "em.iterations=3", "runtime.num_cpus=2")]
# TD3 grown from one policy, the replay as shipped: a split after the warm-up's E-step (its two children
# copies of the parent's learner and replay, each in its slot's next life on disk) on trial for 3 M-steps;
# killed after checkpoint 2, in the trial, so the resume restores the children's replays from their
# lives' segments and trains them on
TD3_GROW = [f"--set={kv}" for kv in (*PENDULUM, "em.n_policies=grow", "em.max_policies=2", "em.iterations=5",
                                       "em.grow_warmup=1", "em.split_trial=3", "runtime.num_cpus=2")]
# The Atari smoke at a reduced budget, its collector and its replay settings as shipped
ATARI_DEFAULTS = [f"--set={kv}" for kv in ("em.n_policies=1", "em.steps_per_m_step=300", "em.eval_steps=60",
                                             "algorithm.min_replay=100", "runtime.collector_sync_steps=100",
                                             "em.iterations=3", "runtime.num_cpus=2")]


@pytest.mark.ray
@pytest.mark.parametrize("config,args,kill_after", [
    (CONFIGS / "pendulum.yaml", TD3_DEFAULTS, 2),         # TD3 resumes exactly with the shipped defaults
    (CONFIGS / "pendulum.yaml", TD3_GROW, 2),             # TD3 grown from one policy, resumed in a split's trial
    (CONFIGS / "atari_smoke.yaml", ATARI_DEFAULTS, 2),    # IQN on Atari, a frame replay fed by a collector
    # killed while an E-step and an M-step run at once (every iteration after the first overlaps)
    (GRID, ["--set", "em.iterations=15", "--set", "runtime.num_cpus=2", "--set", "em.schedule=overlap"], 5),
    # a growing run (em.n_policies grow), killed with splits started, kept and undone before it: the
    # children's copies are in the checkpoints, the state is rebuilt from the E-steps' returns
    (GRID, ["--set", "em.iterations=15", "--set", "runtime.num_cpus=2", "--set", "em.n_policies=grow",
            "--set", "em.max_policies=4"], 7),
], ids=["td3-defaults", "td3-grow", "iqn-atari-collector-defaults", "tabular-overlap", "tabular-grow"])
def test_resume_after_kill_9_variants(tmp_path, config, args, kill_after):
    # the tabular runs' uninterrupted halves in this process (InlineWorkers play what the Ray actors
    # play: tests/ray/test_ray.py), without a second local Ray beside the killed run's (54 s -> 38 s
    # alone on one core); TD3 and IQN with replay actors (on Ray) give other digits than in-process
    resumed = kill_9_and_resume(tmp_path, config, args, kill_after, straight_in_process=config == GRID)
    if args is TD3_GROW:       # the resume went on inside the split's trial: from its children's copies
        import pyarrow.parquet as pq

        events = pq.read_table(tmp_path / "killed" / "metrics" / "splits.parquet").to_pydict()
        at, kinds = resumed["resumes"][0]["iteration"], events["event"]
        began = [it for kind, it in zip(kinds, events["iteration"]) if kind == "split"]
        judged = [it for kind, it in zip(kinds, events["iteration"]) if kind != "split"]
        assert began and began[0] < at <= (judged + [99])[0], (list(zip(kinds, events["iteration"])), at)
