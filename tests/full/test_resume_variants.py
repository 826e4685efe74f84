"""The kill -9 resume variants beyond the gate's (tests/system/test_resume_e2e.py): TD3 with its replay
on disk, and tabular Q killed while an E-step and an M-step run at once."""

import pytest

from conftest import CONFIGS, PENDULUM, kill_9_and_resume


GRID = CONFIGS / "corner_grid.yaml"

# One policy on both pendulums: a learner and its persisted replay, as few actors as this resume needs.
TD3_PERSISTED = [f"--set={kv}" for kv in (*PENDULUM, "em.n_policies=1", "replay.persist=true",
                                            "replay.segment_rows=150", "em.iterations=4", "runtime.num_cpus=2")]


@pytest.mark.ray
@pytest.mark.parametrize("config,args,kill_after", [
    (CONFIGS / "pendulum.yaml", TD3_PERSISTED, 2),        # TD3 with its replay on disk resumes exactly too
    # killed while an E-step and an M-step run at once (every iteration after the first overlaps)
    (GRID, ["--set", "em.iterations=15", "--set", "runtime.num_cpus=2", "--set", "em.schedule=overlap"], 5),
], ids=["td3-persisted-replay", "tabular-overlap"])
def test_resume_after_kill_9_variants(tmp_path, config, args, kill_after):
    kill_9_and_resume(tmp_path, config, args, kill_after)
