"""MinAtar as a task set (tasks/minatar.py): the games through the package's gymnasium environments,
one padded frame per state, IQN's MinAtar torso, the normalised scores, and the smoke job on Ray."""

import re

import numpy as np
import pytest

from conftest import cli, smoke_run



@pytest.mark.slow
def test_the_minatar_smoke_config_runs_em_with_iqn_on_ray(tmp_path, capfd):
    from emcluster_dist.tasks.minatar import dqn_normalised

    # 100 evaluation steps per pair instead of the config's 200: the E-step's machinery, at half its cost
    out, summary, acc = smoke_run("minatar_smoke.yaml", tmp_path / "r", 600, "em.eval_steps=100")
    assert "algorithm: iqn, 5 heads (5, 3, 3, 6, 4 actions)" in out.stdout
    assert "starting Ray: 2 learners, 1 evaluators, 2 collectors" in out.stdout
    assert "DQN-normalised score (MinAtar paper, 1M frames) over 5 games: mean" in out.stdout
    assert summary["tasks"] == ["asterix", "breakout", "freeway", "seaquest", "space_invaders"]
    assert summary["env_steps"] >= 2 * 600 and set(summary["dqn_normalised"]) == set(summary["tasks"])
    assert summary["dqn_normalised"]["breakout"] == pytest.approx(dqn_normalised("breakout", summary["returns"][1]))
    assert len(acc.Scalars("eval/dqnns/breakout")) == 2
    held = summary["held_out_dqn_normalised"]
    assert held["breakout"] == pytest.approx(dqn_normalised("breakout", summary["held_out_returns"][1]))
    assert summary["held_out_dqnns_mean"] == pytest.approx(np.mean(list(held.values())))
    # the results page's commands on the finished run (in-process: the run above is the subprocess):
    # the normalised curves and the per-game table
    plotted = cli(capfd, "plot", tmp_path / "r", "--out", tmp_path / "png", "--assignments", "none")
    assert plotted.returncode == 0, plotted.stderr
    assert (tmp_path / "png" / "learning_curves_dqnns.png").is_file()
    lines = plotted.stdout.splitlines()
    at = lines.index("DQN-normalised score (MinAtar paper, 1M frames), mean over tasks:")
    assert "final mean score (95% CI)" in lines[at + 1] and "held out (95% CI)" in lines[at + 1]
    assert float(lines[at + 2].split()[8]) == pytest.approx(summary["held_out_dqnns_mean"], abs=5e-4)
    table = cli(capfd, "analyse", "scores", tmp_path / "r", "--target", "-100")
    assert table.returncode == 0, table.stderr
    (row,) = [line for line in table.stdout.splitlines() if line.startswith("r ")]
    # the count, and how the run was made: uninterrupted
    assert row.endswith("5 of 5  whole") and f"{summary['held_out_returns'][1]:.2f} ({summary['returns'][1]:.2f})" in row
    assert len(re.split(r"\s{2,}", row.strip())) == 1 + 5 + 2     # the run, a cell per game, the count, made: apart
