"""Many runs into one table, and 95% confidence intervals over seeds, on hand-computed data."""

import io
import math

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.observe.aggregate import collect_curves, mean_ci95, mean_return_curves, t_critical_95

from conftest import CONFIGS



def test_t_critical_values_match_the_tables():
    for df, t in {1: 12.706, 9: 2.262, 30: 2.042}.items():
        assert t_critical_95(df) == pytest.approx(t, abs=5e-4)
    assert t_critical_95(40) == pytest.approx(2.0211, abs=1e-3)
    assert t_critical_95(120) == pytest.approx(1.9799, abs=1e-3)
    with pytest.raises(ValueError):
        t_critical_95(0)


def test_mean_and_ci95_on_hand_computed_data():
    mean, half = mean_ci95([1, 2, 3, 4, 5])
    # sd = sqrt(2.5), se = sd / sqrt(5) = 0.70711, t(4) = 2.776
    assert mean == 3.0 and half == pytest.approx(2.776 * math.sqrt(2.5) / math.sqrt(5), rel=2e-4)
    assert mean_ci95([2.0, 2.0, 2.0]) == (2.0, 0.0)
    assert mean_ci95([7.0]) == (7.0, math.inf)
    assert mean_ci95([1.0, float("nan"), 3.0]) == (2.0, pytest.approx(12.706 * math.sqrt(2) / math.sqrt(2), rel=2e-4))
    assert all(math.isnan(v) for v in mean_ci95([]))


def test_iqm_is_scipys_trimmed_mean_and_the_stratified_bootstrap_keeps_every_task():
    from scipy.stats import trim_mean

    from emcluster_dist.observe.aggregate import iqm, stratified_bootstrap_ci

    rng = np.random.default_rng(3)
    for n in (4, 5, 7, 8, 30):
        x = rng.normal(size=n)
        assert iqm(x) == pytest.approx(trim_mean(x, 0.25))
    assert iqm([0, 1, 2, 100]) == 1.5                           # an outlier moves it no further than the middle
    # one task always 0, the other always 1: every resample holds both, so the mean is 0.5 throughout
    assert stratified_bootstrap_ci(np.array([[0.0, 1.0]] * 3), np.mean) == (0.5, 0.5)
    x = rng.normal(size=(5, 4))
    lo, hi = stratified_bootstrap_ci(x, iqm)
    assert lo < iqm(x) < hi and (lo, hi) == stratified_bootstrap_ci(x, iqm)     # seeded
    # a task's column is resampled within itself: the runs' per-task means bound every resample's mean
    lo, hi = stratified_bootstrap_ci(x, np.mean)
    assert x.min(axis=0).mean() <= lo < hi <= x.max(axis=0).mean()


def test_runs_become_one_table_of_assigned_returns_and_curves_over_seeds(tmp_path):
    from emcluster_dist.runner import train
    from emcluster_dist.em import policies_of
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    summaries = {}
    for strategy in ("em", "single"):
        for seed in (0, 1):
            cfg = C.load(CONFIGS / "chain.yaml", [f"em.strategy={strategy}", f"seed={seed}", "em.iterations=3",
                                                  "observe.tensorboard=false"])
            ts = make_task_set(cfg.tasks)
            workers = InlineWorkers(cfg, policies_of(cfg.em, len(ts.names)))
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
    assert em["ci95"][-1] == pytest.approx(12.706 * np.std(finals, ddof=1) / math.sqrt(2), rel=2e-4)
    assert em["env_steps"][-1] == pytest.approx(np.mean([summaries["em", s]["env_steps"] for s in (0, 1)]))
    with pytest.raises(FileNotFoundError, match="not a run directory"):
        collect_curves([tmp_path / "nothing"])


def test_plot_writes_the_learning_curves_and_an_assignment_picture_per_run(tmp_path):
    from PIL import Image

    from emcluster_dist.runner import train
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


def test_plot_draws_live_policies_and_evaluation_steps_where_runs_raced(tmp_path):
    import pyarrow.parquet as pq
    from PIL import Image

    from emcluster_dist.observe.aggregate import e_step_curves
    from emcluster_dist.observe.plots import _saved, plot
    from emcluster_dist.runner import train
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    for e_step in ("full", "racing"):
        for seed in (0, 1):
            cfg = C.load(CONFIGS / "corner_grid.yaml", [f"em.e_step={e_step}", f"seed={seed}", "em.iterations=12",
                                                        "em.eval_episodes=10", "observe.tensorboard=false"])
            train(cfg, make_task_set(cfg.tasks), tmp_path / "sweep" / f"em-{e_step}-seed{seed}", resume=False,
                  stream=io.StringIO(), workers=InlineWorkers(cfg, 4))
    groups = e_step_curves(sorted((tmp_path / "sweep").iterdir()))
    assert set(groups) == {"em e_step=full", "em e_step=racing"}
    full, racing = groups["em e_step=full"], groups["em e_step=racing"]
    assert full["saved"] == 0.0 and 0.0 < racing["saved"] < 1.0 and (full["live_policies"] == 4).all()
    tables = [pq.read_table(tmp_path / "sweep" / f"em-racing-seed{s}" / "metrics" / "e_steps.parquet").to_pydict()
              for s in (0, 1)]
    assert racing["eval_steps_spent"].tolist() == pytest.approx(np.mean([t["eval_steps_spent"] for t in tables], axis=0))
    spent, full_steps = (sum(sum(t[k]) for t in tables) for k in ("eval_steps_spent", "eval_steps_full"))
    assert racing["saved"] == pytest.approx(1 - spent / full_steps)
    written = plot([tmp_path / "sweep"], tmp_path / "png", assignments=[])
    assert sorted(p.name for p in written) == ["e_steps.png", "learning_curves.png", "learning_curves_em.png"]
    with Image.open(tmp_path / "png" / "e_steps.png") as img:
        assert img.size[0] >= 800 and len(np.unique(np.asarray(img.convert("RGB")).reshape(-1, 3), axis=0)) > 20
    assert racing["policies"] is None and racing["saved_against_all"] == racing["saved"]
    # automatic n: what it saves is against scoring all max_policies every E-step, not racing's share
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.n_policies=auto", "em.iterations=12", "observe.tensorboard=false"])
    train(cfg, make_task_set(cfg.tasks), tmp_path / "auto" / "em-seed0", resume=False, stream=io.StringIO(),
          workers=InlineWorkers(cfg, cfg.em.max_policies))
    (auto,) = e_step_curves([tmp_path / "auto" / "em-seed0"]).values()
    t = pq.read_table(tmp_path / "auto" / "em-seed0" / "metrics" / "e_steps.parquet").to_pydict()
    every = sum(f * 8 / live for f, live in zip(t["eval_steps_full"], t["live_policies"]))
    assert auto["policies"] == 8 and auto["saved"] == 0.0 and min(t["live_policies"]) < 8
    assert auto["saved_against_all"] == pytest.approx(1 - sum(t["eval_steps_spent"]) / every) and auto["saved_against_all"] > 0.1
    assert _saved("em", auto).startswith(f"em: {100 * auto['saved_against_all']:.0f}% saved against scoring all 8 policies")
    assert _saved("em e_step=racing", racing) == f"em e_step=racing: racing saved {100 * racing['saved']:.0f}%"


def test_titles_name_the_task_set_and_setting_and_every_curve_has_its_own_colour(tmp_path):
    from emcluster_dist.observe.aggregate import collect_curves
    from emcluster_dist.observe.plots import colours, setting
    from emcluster_dist.runner import train
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    for n in (10, 12, 20):
        assert len(set(colours(n))) == n                     # tab10 alone repeats after 10 (12 curves of grid_n)
    for n in (2, 3):
        cfg = C.load(CONFIGS / "chain.yaml", [f"em.n_policies={n}", "em.iterations=2", "observe.tensorboard=false"])
        train(cfg, make_task_set(cfg.tasks), tmp_path / f"em-n_policies={n}-seed0", resume=False, stream=io.StringIO(),
              workers=InlineWorkers(cfg, n))
    dirs = sorted(tmp_path.iterdir())
    assert setting(dirs, collect_curves(dirs)) == "chain, 10 tasks, by n_policies"
    assert setting(dirs[:1], collect_curves(dirs[:1])) == "chain, 10 tasks"


def test_welch_interval_of_a_difference_on_hand_computed_data():
    from emcluster_dist.observe.aggregate import diff_ci95

    # a: mean 2, var 1, n 3; b: mean 5, var 20/3, n 4. se^2 = 1/3 + 5/3 = 2;
    # df = 4 / ((1/3)^2/2 + (5/3)^2/3) = 4.08 -> t(4) = 2.776
    diff, half = diff_ci95([1, 2, 3], [2, 4, 6, 8])
    assert diff == -3.0 and half == pytest.approx(2.776 * math.sqrt(2), rel=2e-4)
    assert diff_ci95([1.0, 1.0], [0.0, 0.0]) == (1.0, 0.0)
    assert diff_ci95([3.0], [1.0, 2.0]) == (1.5, math.inf)
    assert all(math.isnan(v) for v in diff_ci95([], [1.0]))


def _synthetic(strategy, seed, run, per_iteration, variant="", steps=100):
    """A curves table of two tasks held by policy 0: per_iteration = [(return of a, return of b), ...]."""
    from emcluster_dist.observe.aggregate import curves_table

    its = [i for i in range(len(per_iteration)) for _ in range(2)]
    tasks = ["a", "b"] * len(per_iteration)
    returns = {"iteration": its, "task": tasks, "policy": [0] * len(its),
               "return": [r for pair in per_iteration for r in pair]}
    assigned = {"iteration": its, "env_steps": [steps * i for i in its], "task": tasks, "policy": [0] * len(its)}
    return curves_table(strategy, seed, run, returns, assigned, variant)


def test_steps_to_95_percent_of_optimal_the_tail_mean_and_the_return_gap():
    import pyarrow as pa

    from emcluster_dist.observe.aggregate import mean_return_curves, return_gaps, run_stats, summary_text

    table = pa.concat_tables([
        # mean fraction of optimal (10, 10): 0.3, 0.925, 0.96, 1.0 -> first >= 0.95 at E-step 2 (200 steps)
        _synthetic("em", 0, "em-n2-seed0", [(2, 4), (9, 9.5), (10, 9.2), (10, 10)], "n_policies=2"),
        # 0.5, 0.95 -> E-step 1 already (100 steps)
        _synthetic("em", 1, "em-n2-seed1", [(5, 5), (9.5, 9.5), (9, 9), (8, 8)], "n_policies=2"),
        _synthetic("random_fixed", 0, "rf-n2-seed0", [(1, 1), (2, 2), (3, 3), (4, 4)], "n_policies=2"),
        _synthetic("random_fixed", 1, "rf-n2-seed1", [(1, 1), (2, 2), (2, 2), (2, 2)], "n_policies=2"),
    ])
    optimal = {run: {"a": 10.0, "b": 10.0} for run in ("em-n2-seed0", "em-n2-seed1", "rf-n2-seed0", "rf-n2-seed1")}
    stats = run_stats(table, optimal, tail=0.5)                  # the last 2 of 4 E-steps
    assert stats["em-n2-seed0"]["steps_to"] == 200 and stats["em-n2-seed1"]["steps_to"] == 100
    assert stats["rf-n2-seed0"]["steps_to"] is None
    assert stats["em-n2-seed0"]["final"] == 10.0 and stats["em-n2-seed0"]["tail"] == pytest.approx(9.8)
    assert stats["em-n2-seed1"]["tail"] == 8.5 and stats["em-n2-seed1"]["env_steps"] == 300
    gaps = return_gaps(stats)
    # em tails 9.8, 8.5; random tails 3.5, 2 -> gap 6.4; Welch df = 0.985^2 / (0.4225^2 + 0.5625^2) = 1.96
    gap, half, na, nb = gaps["n_policies=2"]
    se = math.sqrt(np.var([9.8, 8.5], ddof=1) / 2 + np.var([3.5, 2.0], ddof=1) / 2)
    assert gap == pytest.approx(6.4) and na == nb == 2
    assert half == pytest.approx(12.706 * se, rel=2e-4)         # rounded down to 1 degree of freedom
    curves = mean_return_curves(table)
    assert list(curves) == ["em n_policies=2", "random_fixed n_policies=2"]
    assert curves["em n_policies=2"]["variant"] == "n_policies=2"
    text = summary_text(table, optimal, tail=0.5)
    row = next(line for line in text.splitlines() if line.startswith("em n_policies=2"))
    assert "150 +- 635" in row and row.endswith("2/2")        # steps to 95%: mean 150, 12.706 * 50
    assert next(line for line in text.splitlines() if line.startswith("random_fixed")).endswith("0/2")
    assert "return gap, em - random_fixed" in text and "6.400" in text
    assert "env steps to" not in summary_text(table)            # no optima known: no such column
    held = {"em-n2-seed0": 9.0, "em-n2-seed1": 8.0, "rf-n2-seed0": 3.0, "rf-n2-seed1": 2.0}
    text = summary_text(table, held_out=held)
    assert "held out (95% CI)" in text.splitlines()[0]
    row = next(line for line in text.splitlines() if line.startswith("em n_policies=2"))
    assert "8.500 +- 6.353" in row                              # mean 8.5, 12.706 * 0.5
    assert "held out" not in summary_text(table, held_out={"em-n2-seed0": 9.0})    # not every run has one


def test_a_run_s_variant_is_what_sets_its_config_apart():
    from emcluster_dist.observe.aggregate import variants

    base = {"seed": 0, "name": "g", "em": {"strategy": "em", "n_policies": 4}, "runtime": {"learner_cpus": 0.1}}
    other = {"seed": 1, "name": "g", "em": {"strategy": "random_fixed", "n_policies": 2},
             "runtime": {"learner_cpus": 0.2}}
    assert variants({"a": base, "b": other}) == {"a": "n_policies=4", "b": "n_policies=2"}
    assert variants({"a": base, "b": dict(base, seed=3)}) == {"a": "", "b": ""}
    # a run from before a key existed ran with its default: not a variant of its own
    old, new = {"em": {"e_step": "full"}}, {"em": {"e_step": "racing", "racing_margin": 0.01}}
    assert variants({"old": old, "new": new}) == {"old": "e_step=full", "new": "e_step=racing"}
    racing = {"em": {"e_step": "racing"}}
    assert variants({"old": racing, "new": {"em": {"e_step": "racing", "racing_margin": 0.0}}}) == \
        {"old": "racing_margin=0.01", "new": "racing_margin=0.0"}
    # a key that does not act in a run (racing_margin without racing, retire_after without auto) is
    # not a variant there
    assert variants({"a": {"em": {"e_step": "full", "racing_margin": 0.5, "retire_after": 5}},
                     "b": {"em": {"e_step": "racing", "racing_margin": 0.01, "retire_after": None}}}) == \
        {"a": "e_step=full", "b": "e_step=racing"}


def test_plot_of_an_ablation_draws_a_picture_per_strategy_and_the_return_gap(tmp_path):
    from PIL import Image

    from emcluster_dist.runner import train
    from emcluster_dist.observe.plots import plot
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    for strategy in ("em", "random_fixed"):
        for n in (2, 3):
            for seed in (0, 1):
                cfg = C.load(CONFIGS / "corner_grid.yaml", [f"em.strategy={strategy}", f"seed={seed}",
                                                            f"em.n_policies={n}", "em.iterations=2",
                                                            "observe.tensorboard=false"])
                train(cfg, make_task_set(cfg.tasks), tmp_path / "ab" / f"{strategy}-n_policies{n}-seed{seed}",
                      resume=False, stream=io.StringIO(), workers=InlineWorkers(cfg, n))
    printed = io.StringIO()
    written = plot([tmp_path / "ab"], tmp_path / "png", assignments=["em-n_policies3-seed1"], stream=printed)
    assert sorted(p.name for p in written) == ["assignments_em-n_policies3-seed1.png", "learning_curves.png",
                                               "learning_curves_em.png", "learning_curves_random_fixed.png",
                                               "return_gap.png"]
    for path in written:
        with Image.open(path) as img:
            img.verify()
    text = printed.getvalue()
    rows = [line.split()[:3] for line in text.splitlines()[1:5]]
    assert rows == [["em", "n_policies=2", "2"], ["em", "n_policies=3", "2"],
                    ["random_fixed", "n_policies=2", "2"], ["random_fixed", "n_policies=3", "2"]]
    assert "env steps to 95% of optimal" in text and "return gap, em - random_fixed" in text
    with pytest.raises(FileNotFoundError, match="--assignments: no run directory 'em-seed9'"):
        plot([tmp_path / "ab"], tmp_path / "png", assignments=["em-seed9"])


def test_the_e_step_from_which_the_final_clustering_held_by_hand():
    import pyarrow as pa

    from emcluster_dist.observe.aggregate import clustering, curves_table, run_stats, settled_at, summary_text

    a, b = frozenset({frozenset("ab"), frozenset("c")}), frozenset({frozenset("abc")})
    c = frozenset({frozenset("ac"), frozenset("b")})
    assert settled_at([b, a, c, a, a]) == 3 and settled_at([a, a, a]) == 0 and settled_at([a, b]) == 1
    # policies renumbered, the same partition
    assert clustering({"a": 0, "b": 0, "c": 1}) == clustering({"a": 3, "b": 3, "c": 2}) == a

    def run(name, strategy, policies):       # tasks a, b, c; E-steps 0.. with these assignments
        its = [i for i in range(len(policies)) for _ in "abc"]
        returns = {"iteration": its, "task": list("abc") * len(policies), "policy": [p for ps in policies for p in ps],
                   "return": [1.0] * len(its)}
        assigned = {"iteration": its, "env_steps": [10 * i for i in its], "task": list("abc") * len(policies),
                    "policy": [p for ps in policies for p in ps]}
        return curves_table(strategy, int(name[-1]), name, returns, assigned)

    table = pa.concat_tables([
        run("em-seed0", "em", [(0, 1, 2), (0, 0, 1), (1, 1, 0), (1, 1, 0)]),    # {ab}{c} from E-step 1 on
        run("em-seed1", "em", [(0, 0, 0), (0, 1, 0), (0, 1, 1), (2, 1, 1)]),    # {a}{bc} from E-step 2
        run("single-seed0", "single", [(0, 0, 0)] * 4),
    ])
    stats = run_stats(table)
    assert [stats[r]["settled"] for r in ("em-seed0", "em-seed1", "single-seed0")] == [1, 2, 0]
    text = summary_text(table)
    assert "E-step from which the final clustering held" in text
    (line,) = [l for l in text.splitlines() if l.strip().startswith("em ") and "median" in l]
    assert line.split()[1:] == ["median", "1.5,", "range", "1-2:", "em-seed0", "1,", "em-seed1", "2"]
    assert not [l for l in text.splitlines() if l.strip().startswith("single") and "median" in l]


def test_normalised_curves_score_each_return_and_drop_the_tasks_without_a_reference():
    import pyarrow as pa

    from emcluster_dist.observe.aggregate import CURVES_SCHEMA, normalised_curves, summary_text

    rows = {"strategy": ["em"] * 4, "variant": [""] * 4, "seed": [0] * 4, "run": ["em-seed0"] * 4,
            "iteration": [0, 0, 1, 1], "env_steps": [0, 0, 100, 100], "task": ["a", "b", "a", "b"],
            "policy": [0, 1, 0, 0], "return": [1.0, 5.0, 3.0, math.nan]}
    curves = pa.table(rows, schema=CURVES_SCHEMA)
    scored = normalised_curves(curves, lambda task, r: (r - 1.0) / 2.0 if task == "a" else None)
    assert scored.schema == CURVES_SCHEMA
    assert scored["task"].to_pylist() == ["a", "a"] and scored["return"].to_pylist() == [0.0, 1.0]
    both = normalised_curves(curves, lambda task, r: r / 10.0)
    assert both["return"].to_pylist()[:3] == [0.1, 0.5, 0.3] and math.isnan(both["return"].to_pylist()[3])
    text = summary_text(scored, quantity="mean score", held_out={"em-seed0": 0.75})
    assert "final mean score (95% CI)" in text.splitlines()[0] and "held out" in text.splitlines()[0]
    assert text.splitlines()[1].split()[2] == "1.000"        # the last E-step's mean score
