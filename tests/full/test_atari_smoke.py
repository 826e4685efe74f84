"""configs/atari_smoke.yaml end to end: EM with IQN on real ALE games, a head and a frame replay per
game, on a local Ray."""

import numpy as np
import pytest


pytest.importorskip("ale_py")


@pytest.mark.ray
@pytest.mark.slow
def test_the_atari_smoke_config_runs_em_with_iqn_end_to_end(tmp_path):
    import pyarrow.parquet as pq

    from conftest import smoke_run

    out, summary, acc = smoke_run("atari_smoke.yaml", tmp_path / "r")
    assert "algorithm: iqn, 2 heads (6, 6 actions)" in out.stdout
    assert "starting Ray: 2 learners, 1 evaluators, 2 collectors" in out.stdout
    from emcluster_dist import precision

    auto = precision.choose("auto", "cpu")             # what this machine's flags choose, in every actor
    assert f"acting: {auto.dtype} on 1 evaluator, 2 learners, 2 collectors ({auto.why})" in out.stdout
    assert "human-normalised score over 2 games: mean" in out.stdout
    assert summary["tasks"] == ["SpaceInvaders", "DemonAttack"] and summary["env_steps"] >= 2 * 600
    assert all(r >= 0 for r in summary["returns"])                 # raw game scores
    hns = summary["human_normalised"]
    assert set(hns) == {"SpaceInvaders", "DemonAttack"}
    assert hns["SpaceInvaders"] == pytest.approx((summary["returns"][0] - 148.0) / (1668.7 - 148.0))
    assert summary["hns_median"] == pytest.approx(np.median(list(hns.values())))
    assert pq.read_table(tmp_path / "r" / "metrics" / "returns.parquet").num_rows == 2 * 2 * 2
    (steps,) = [e.value for e in acc.Scalars("train/env_steps")]
    assert steps >= 2 * 600
