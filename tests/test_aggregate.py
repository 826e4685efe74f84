"""Many runs into one table, and 95% confidence intervals over seeds, on hand-computed data."""
import io
import math

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.observe.aggregate import collect_curves, mean_ci95, mean_return_curves, t_critical_95

from conftest import CONFIGS


def test_t_critical_values_match_the_tables():
    assert t_critical_95(1) == 12.706 and t_critical_95(9) == 2.262 and t_critical_95(30) == 2.042
    assert t_critical_95(40) == pytest.approx(2.0211, abs=1e-3)
    assert t_critical_95(120) == pytest.approx(1.9799, abs=1e-3)
    with pytest.raises(ValueError):
        t_critical_95(0)


def test_mean_and_ci95_on_hand_computed_data():
    mean, half = mean_ci95([1, 2, 3, 4, 5])
    # sd = sqrt(2.5), se = sd / sqrt(5) = 0.70711, t(4) = 2.776
    assert mean == 3.0 and half == pytest.approx(2.776 * math.sqrt(2.5) / math.sqrt(5))
    assert mean_ci95([2.0, 2.0, 2.0]) == (2.0, 0.0)
    assert mean_ci95([7.0]) == (7.0, math.inf)
    assert mean_ci95([1.0, float("nan"), 3.0]) == (2.0, pytest.approx(12.706 * math.sqrt(2) / math.sqrt(2)))
    assert all(math.isnan(v) for v in mean_ci95([]))


def test_runs_become_one_table_of_assigned_returns_and_curves_over_seeds(tmp_path):
    from emcluster_dist.cli import train
    from emcluster_dist.driver import build_strategy
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    summaries = {}
    for strategy in ("em", "single"):
        for seed in (0, 1):
            cfg = C.load(CONFIGS / "chain.yaml", [f"em.strategy={strategy}", f"seed={seed}", "em.iterations=3",
                                                  "observe.tensorboard=false"])
            ts = make_task_set(cfg.tasks)
            workers = InlineWorkers(cfg, build_strategy(cfg, len(ts.names)).n_policies)
            run = tmp_path / f"{strategy}-seed{seed}"
            summaries[strategy, seed] = train(cfg, ts, run, resume=False, stream=io.StringIO(), workers=workers)
    table = collect_curves(sorted(tmp_path.iterdir()))
    assert table.num_rows == 4 * 4 * 10                     # 4 runs x 4 E-steps x 10 tasks
    rows = table.to_pydict()
    last = [r for r, s, seed, it in zip(rows["return"], rows["strategy"], rows["seed"], rows["iteration"])
            if (s, seed, it) == ("em", 1, 3)]
    assert last == pytest.approx(summaries["em", 1]["returns"])   # the final E-step is the summary's
    curves = mean_return_curves(table)
    assert set(curves) == {"em", "single"}
    em = curves["em"]
    assert len(em["mean"]) == 4 and (em["seeds"] == 2).all()
    finals = [summaries["em", s]["mean_return"] for s in (0, 1)]
    assert em["mean"][-1] == pytest.approx(np.mean(finals))
    assert em["ci95"][-1] == pytest.approx(12.706 * np.std(finals, ddof=1) / math.sqrt(2))
    assert em["env_steps"][-1] == pytest.approx(np.mean([summaries["em", s]["env_steps"] for s in (0, 1)]))
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        collect_curves([tmp_path / "nothing"])


def test_plot_writes_the_learning_curves_and_an_assignment_picture_per_run(tmp_path):
    from PIL import Image

    from emcluster_dist.cli import train
    from emcluster_dist.observe.plots import plot
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    for strategy, seed in (("em", 0), ("em", 1), ("single", 0)):
        cfg = C.load(CONFIGS / "corner_grid.yaml", [f"em.strategy={strategy}", f"seed={seed}", "em.iterations=4",
                                                    "observe.tensorboard=false"])
        ts = make_task_set(cfg.tasks)
        n = 4 if strategy == "em" else 1
        train(cfg, ts, tmp_path / "sweep" / f"{strategy}-seed{seed}", resume=False, stream=io.StringIO(),
              workers=InlineWorkers(cfg, n))
    written = plot([tmp_path / "sweep"], tmp_path / "png")
    names = sorted(p.name for p in written)
    assert names == ["assignments_em-seed0.png", "assignments_em-seed1.png", "assignments_single-seed0.png",
                     "learning_curves.png"]
    for path in written:
        with Image.open(path) as img:
            img.verify()                                     # a whole, valid PNG
        with Image.open(path) as img:
            w, h = img.size
            assert img.format == "PNG" and w >= 400 and h >= 200
            colours = np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0)
            assert len(colours) > 20                         # lines, bands, dots: not a blank canvas
    with pytest.raises(FileNotFoundError, match="no run directory"):
        plot([tmp_path / "png"], tmp_path / "x")
