"""`emcluster plot RUN_DIR...`: the paper's pictures from run directories (Figs. 2-4, 7, 8, 12),
and the summary table of the runs (observe.aggregate.summary_text).

- `learning_curves.png`: per (strategy, variant), the mean over seeds of the mean return over tasks
  (of each task's assigned policy, at each E-step) against training env steps, with its 95%
  confidence band (observe.aggregate.mean_return_curves).
- `learning_curves_<strategy>.png`, where the runs have variants (a `--vary` sweep): one strategy's
  curves, one per variant (Fig. 7 for em over n_policies).
- `return_gap.png`, where em and random_fixed ran two or more variants each: the gap between their
  mean returns over training, per variant, and its mean over the last 10% of E-steps against the
  variant with a 95% interval (Fig. 12).
- `e_steps.png`, where a run used `em.n_policies: auto` or `em.e_step: racing`: per group, the live
  policies and the evaluation steps spent at each E-step against training env steps, with the
  share of evaluation steps saved: racing's, and with automatic n against scoring all
  max_policies every E-step (observe.aggregate.e_step_curves).
- Titles name the task set, its task count and what the runs vary (`setting`).
- `assignments_<run>.png`: per run, a panel per policy; at each E-step a dot per task the policy
  holds, at that task's row, coloured by the policy's return on it.

matplotlib with the Agg backend (no display needed).
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from emcluster_dist.observe.aggregate import (collect_curves, e_step_curves, mean_return_curves, normalised_curves,
                                              return_gaps, run_stats, summary_text)

X_LABEL = "training env steps (summed over the run's policies; evaluation steps not counted)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path, tight_layout: bool = True):
    """Write `fig` to `path` (a file, its directory made if missing, or a buffer) and free it; returns `path`."""
    if isinstance(path, (str, Path)):
        Path(path).parent.mkdir(parents=True, exist_ok=True)
    if tight_layout:
        fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    _pyplot().close(fig)
    return path


def run_dirs_in(paths) -> list[Path]:
    """Run directories named, or found one level inside a named sweep directory."""
    out = []
    for p in map(Path, paths):
        if (p / "config.yaml").exists():
            out.append(p)
        elif p.is_dir():
            out.extend(sorted(d for d in p.iterdir() if (d / "config.yaml").exists()))
    return out


def _steps(x: float) -> str:
    """An env-step tick: 0, 50k, 1.5M."""
    if abs(x) >= 1e6:
        return f"{x / 1e6:g}M"
    return f"{x / 1e3:g}k" if x else "0"


def steps_axis(ax) -> None:
    """At most 5 env-step ticks on `ax`'s x axis, written short (they ran together in narrow panels)."""
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(nbins=5))
    ax.xaxis.set_major_formatter(lambda x, _: _steps(x))


LINE_STYLES = ("-", "--", ":", "-.")


def _seeds(n: int) -> str:
    return f"{n} seed" if n == 1 else f"{n} seeds"


def _band(ax, x, mean, half, name, colour, style="-"):
    ax.plot(x, mean, label=name, color=colour, linestyle=style)
    half = np.where(np.isfinite(half), half, 0.0)
    ax.fill_between(x, mean - half, mean + half, color=colour, alpha=0.2)


def colours(n: int) -> list:
    """`n` distinct colours: tab10's, tab20's past 10 curves (tab10 repeats its colours after 10)."""
    import matplotlib

    cmap = matplotlib.colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(n)]


def learning_curves(curves: pa.Table, path, title: str | None = None, strategy: str | None = None,
                    ylabel: str = "mean greedy return over tasks (95% CI over seeds)"):
    """Mean return (or what `curves` holds: normalised scores) with a 95% band per (strategy, variant)
    group; only `strategy`'s groups if given. Each group its own colour, each strategy its own line style."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    groups = [(name, c) for name, c in mean_return_curves(curves).items()
              if strategy is None or c["strategy"] == strategy]
    strategies = list(dict.fromkeys(c["strategy"] for _, c in groups))
    for (name, c), colour in zip(groups, colours(len(groups))):
        _band(ax, c["env_steps"], c["mean"], c["ci95"], f"{c['variant'] if strategy else name} ({_seeds(int(c['seeds'][0]))})",
              colour, LINE_STYLES[strategies.index(c["strategy"]) % len(LINE_STYLES)])
    ax.set_xlabel(X_LABEL, fontsize=8)
    steps_axis(ax)
    ax.set_ylabel(ylabel)
    ax.set_title(title or (f"{strategy}: learning curves" if strategy else "learning curves"), fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return _save(fig, path)


def return_gap(curves: pa.Table, path, a: str = "em", b: str = "random_fixed", title: str | None = None):
    """Left: mean return of `a` minus that of `b` over training, per variant (E-steps both reached, at
    `a`'s mean env steps). Right: that gap's mean over the last 10% of E-steps against the variant,
    with its 95% interval (Welch's t over the runs)."""
    plt = _pyplot()
    groups = mean_return_curves(curves)
    gaps = return_gaps(run_stats(curves), a, b)
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2), dpi=100)
    for variant in gaps:
        ca = next(c for c in groups.values() if (c["strategy"], c["variant"]) == (a, variant))
        cb = next(c for c in groups.values() if (c["strategy"], c["variant"]) == (b, variant))
        k = min(len(ca["mean"]), len(cb["mean"]))
        left.plot(ca["env_steps"][:k], ca["mean"][:k] - cb["mean"][:k], label=variant or "(all)")
    left.axhline(0.0, color="grey", lw=0.8)
    left.set_xlabel(X_LABEL, fontsize=7)
    steps_axis(left)
    left.set_ylabel(f"mean return, {a} - {b}")
    left.set_title("return gap over training", fontsize=10)
    left.legend(fontsize=7)
    left.grid(alpha=0.3)
    names = list(gaps)
    mean = np.array([gaps[v][0] for v in names])
    half = np.array([gaps[v][1] for v in names])
    right.errorbar(range(len(names)), mean, yerr=np.where(np.isfinite(half), half, 0.0), fmt="o-", capsize=4)
    right.axhline(0.0, color="grey", lw=0.8)
    right.set_xticks(range(len(names)), [v or "(all)" for v in names], fontsize=8, rotation=20)
    right.set_ylabel(f"{a} - {b}, last 10% of E-steps (95% CI)")
    right.set_title("return gap at the end of training", fontsize=10)
    right.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def assignment_picture(curves: pa.Table, run: str, path, title: str | None = None):
    """The assignment picture of one run (`run` is its directory name in `curves`); `path` may be a file
    object (TensorBoard's copy)."""
    plt = _pyplot()
    d = curves.filter(pc.equal(curves["run"], run)).to_pydict()
    tasks = list(dict.fromkeys(d["task"]))
    policies = sorted(set(d["policy"]))
    n = max(policies) + 1 if policies else 1
    returns = np.array(d["return"], dtype=np.float64)
    finite = returns[np.isfinite(returns)]
    lo, hi = (finite.min(), finite.max()) if len(finite) else (0.0, 1.0)
    # at least 3.4 inches high, the top 0.5 of them for the title: with a few tasks the title ran into the
    # panels' titles and the colour bar's label was longer than the bar
    height = max(0.25 * len(tasks) + 1.8, 3.4)
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n + 1.5, height), dpi=100, sharex=True, sharey=True, squeeze=False)
    fig.subplots_adjust(top=1 - 0.5 / height)
    scatter = None
    for p in range(n):
        ax = axes[0, p]
        rows = [i for i, q in enumerate(d["policy"]) if q == p]
        scatter = ax.scatter([d["env_steps"][i] for i in rows], [tasks.index(d["task"][i]) for i in rows],
                             c=[returns[i] for i in rows], cmap="viridis", vmin=lo, vmax=hi if hi > lo else lo + 1,
                             s=14)
        ax.set_title(f"policy {p}", fontsize=9)
        ax.set_xlabel("training env steps", fontsize=8)
        ax.tick_params(labelsize=7)
        steps_axis(ax)
    axes[0, 0].set_yticks(range(len(tasks)), tasks, fontsize=7)
    axes[0, 0].set_ylim(-0.5, len(tasks) - 0.5)
    if scatter is not None:
        fig.colorbar(scatter, ax=axes[0, :].tolist(), label="greedy return of the assigned policy")
    fig.suptitle(f"{title or run}: tasks held by each policy at each E-step", fontsize=10)
    return _save(fig, path, tight_layout=False)


def growth_tree(run_dir: Path) -> dict | None:
    """A growing run's tree (em.n_policies grow) from its metrics: None without metrics/splits.parquet.
    Nodes are the policies that carried a cluster: the first policy, and the two children of each kept
    split, each with its slot, the E-step it was born at (its split's start), the E-step its split was
    kept at (its line is dashed before), the E-step it ended at (its split kept into children, or the
    last E-step that scored it: one that fell idle stopped there) and its children; `undone` lists
    each undone trial (node, start, end); `leaves`, each childless node's final tasks (none for one
    that stopped before the end)."""
    t_path = Path(run_dir) / "metrics" / "splits.parquet"
    if not t_path.exists():
        return None
    events = pq.read_table(t_path).to_pylist()
    assigned = pq.read_table(Path(run_dir) / "metrics" / "assignments.parquet").to_pydict()
    scored = pq.read_table(Path(run_dir) / "metrics" / "returns.parquet").to_pydict()
    last = max(assigned["iteration"])
    finals = {}
    for it, task, policy in zip(assigned["iteration"], assigned["task"], assigned["policy"]):
        if it == last:
            finals.setdefault(policy, []).append(task)
    seen = {}
    for it, policy in zip(scored["iteration"], scored["policy"]):
        seen.setdefault(policy, set()).add(it)
    nodes = [{"slot": 0, "born": 0, "kept": 0, "end": None, "children": []}]
    live = {0: 0}                   # slot -> node index while it carries a cluster
    trials = {}                     # a split on trial: (parent slot) -> (start, first slot, second slot)
    undone = []
    def close(slot: int, before: int) -> None:
        """The node on `slot` ended before E-step `before`: it stopped, idle (its slot is taken again)."""
        i = live.pop(slot)
        after = [it for it in seen.get(slot, ()) if nodes[i]["born"] <= it < before]
        nodes[i]["end"] = max(after) if after else nodes[i]["kept"]

    for e in events:
        if e["event"] == "split":
            trials[e["parent"]] = (e["iteration"], e["first"], e["second"])
            for slot in (e["first"], e["second"]):
                if slot in live:
                    close(slot, e["iteration"])
            continue
        start, first, second = trials.pop(e["parent"])
        parent = live[e["parent"]]
        if e["event"] == "undone":
            undone.append((parent, start, e["iteration"]))
            continue
        nodes[parent]["end"] = e["iteration"]
        del live[e["parent"]]
        for slot in (first, second):
            nodes.append({"slot": slot, "born": start, "kept": e["iteration"], "end": None, "children": []})
            nodes[parent]["children"].append(len(nodes) - 1)
            live[slot] = len(nodes) - 1
    for slot in list(live):
        close(slot, last + 1)
    leaves = {i: sorted(finals.get(n["slot"], []), key=_natural_key) if n["end"] == last else []
              for i, n in enumerate(nodes) if not n["children"]}
    return {"nodes": nodes, "undone": undone, "leaves": leaves, "last": last}


def _natural_key(text: str) -> list:
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text)]


def tree_picture(run_dir: Path, path, title: str | None = None):
    """A growing run's tree: each policy that carried a cluster a line from the E-step its split began
    (dashed while on trial) to where it ended, each kept split a fork, each undone trial a grey tick
    on its parent's line, and each final policy labelled with its tasks (the leaves)."""
    plt = _pyplot()
    tree = growth_tree(run_dir)
    nodes, y, leaf = tree["nodes"], {}, [0]

    def place(i: int) -> float:
        """Leaves one row apart in the order the tree forked; a node halfway between its children."""
        kids = nodes[i]["children"]
        if kids:
            y[i] = float(np.mean([place(k) for k in kids]))
        else:
            y[i], leaf[0] = float(leaf[0]), leaf[0] + 1
        return y[i]

    place(0)
    height = max(2.8, 0.45 * (len(y) + 2))
    fig, ax = plt.subplots(figsize=(9, height), dpi=100)
    for i, node in enumerate(nodes):
        born, kept, end = node["born"], node["kept"], node["end"]
        if kept > born:
            ax.plot([born, kept], [y[i], y[i]], "--", color="tab:blue", lw=1.5)
        ax.plot([kept, end], [y[i], y[i]], "-", color="tab:blue", lw=2)
        for k in node["children"]:
            ax.plot([nodes[k]["born"]] * 2, [y[i], y[k]], "-", color="tab:blue", lw=1)
        if i in tree["leaves"]:
            tasks = tree["leaves"][i]
            text = (f"policy {node['slot']}: {', '.join(tasks)}" if tasks else
                    f"policy {node['slot']}: stopped at E-step {end}" if end < tree["last"] else
                    f"policy {node['slot']}: no task")
            ax.annotate(text, (end, y[i]), xytext=(6, 0), textcoords="offset points", va="center", fontsize=8)
    for parent, start, end in tree["undone"]:
        ax.plot([start, end], [y[parent] + 0.18] * 2, "-", color="0.6", lw=1)
        ax.plot([end], [y[parent] + 0.18], "x", color="0.5", ms=4)
    ax.set_yticks([])
    ax.set_xlim(-0.5, tree["last"] * 1.45 + 1)
    ax.set_ylim(min(y.values()) - 0.7, max(y.values()) + 0.7)
    ax.set_xlabel("E-step")
    ax.set_title(f"{title or Path(run_dir).name}: the tree of clusters (dashed: a split on trial; grey: "
                 "trials undone)", fontsize=10)
    return _save(fig, path)


def _saved(name: str, c: dict) -> str:
    """What a group's evaluation saved: racing's share of the live policies' full E-steps; with
    em.n_policies auto, against scoring all max_policies every E-step."""
    if c["policies"] is None:            # full E-steps of the live policies (em.n_policies grow): nothing saved
        return f"{name}: racing saved {100 * c['saved']:.0f}%" if c["saved"] > 0.005 else name
    return (f"{name}: {100 * c['saved_against_all']:.0f}% saved against scoring all {c['policies']} policies"
            + (f" (racing {100 * c['saved']:.0f}%)" if c["saved"] > 0.005 else ""))


def e_step_costs(groups: dict[str, dict], path, title: str | None = None):
    """Live policies and evaluation steps spent per E-step against training env steps, per group
    (observe.aggregate.e_step_curves): what em.n_policies auto and em.e_step racing change."""
    plt = _pyplot()
    counted = any(np.isfinite(c["eval_steps_spent"]).any() for c in groups.values())   # older runs: not
    fig, axes = plt.subplots(1, 2 if counted else 1, figsize=(11 if counted else 6, 4.2), dpi=100, squeeze=False)
    left = axes[0, 0]
    for name, c in groups.items():
        left.plot(c["env_steps"], c["live_policies"], label=f"{name} ({_seeds(c['seeds'])})")
    left.set_ylabel("live policies (mean over seeds)")
    left.set_title("policies scored per E-step")
    left.set_ylim(0, max(c["live_policies"].max() for c in groups.values()) + 1)
    left.yaxis.get_major_locator().set_params(integer=True)
    if counted:
        right = axes[0, 1]
        for name, c in groups.items():
            right.plot(c["env_steps"], c["eval_steps_spent"], label=_saved(name, c))
        right.set_ylabel("evaluation steps per E-step (mean over seeds)")
        right.set_title("evaluation steps spent per E-step")
        right.set_ylim(bottom=0)
    for ax in axes[0]:
        ax.set_xlabel(X_LABEL, fontsize=7)
        steps_axis(ax)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _beyond_the_paper(run_dir: Path) -> bool:
    """Whether a run used em.n_policies auto or grow, or em.e_step racing (its config.yaml)."""
    import yaml

    em = (yaml.safe_load((run_dir / "config.yaml").read_text()) or {}).get("em", {})
    return em.get("n_policies") in ("auto", "grow") or em.get("e_step") == "racing"


def setting(run_dirs, curves: pa.Table) -> str:
    """The task set and setting of runs, for titles: the configs' names, the task count, and the keys
    the runs vary (`corner_grid, 16 tasks, by n_policies`)."""
    import yaml

    names = dict.fromkeys((yaml.safe_load((Path(d) / "config.yaml").read_text()) or {}).get("name", "?")
                          for d in run_dirs)
    tasks = len(set(curves["task"].to_pylist()))
    keys = dict.fromkeys(part.split("=")[0] for v in set(curves["variant"].to_pylist()) if v for part in v.split(","))
    return ", ".join([" / ".join(names), f"{tasks} tasks", *([f"by {', '.join(keys)}"] if keys else [])])


def _normaliser(run_dirs):
    """The normalised score of the runs' task set (tasks.scores), or None: where it has no reference
    scores, or the runs are of more than one task set kind."""
    import yaml

    from emcluster_dist.tasks.scores import normaliser

    kinds = {((yaml.safe_load((Path(d) / "config.yaml").read_text()) or {}).get("tasks") or {}).get("kind")
             for d in run_dirs}
    return normaliser(kinds.pop()) if len(kinds) == 1 else None


def plot(paths, out: Path, assignments: list[str] | None = None, stream=None) -> list[Path]:
    """Every picture of the runs in `paths` into `out`, the assignment pictures of every run or of those
    named in `assignments` (directory names); the paths written. With `stream`, the summary table of
    the runs is printed to it first."""
    from emcluster_dist.observe.run_dir import held_out_means, optimal_returns

    dirs = run_dirs_in(paths)
    if not dirs:
        raise FileNotFoundError(f"no run directory in {', '.join(map(str, paths))}")
    if assignments is not None:
        unknown = sorted(set(assignments) - {d.name for d in dirs})
        if unknown:
            raise FileNotFoundError(f"--assignments: no run directory {unknown[0]!r} among the runs")
    curves = collect_curves(dirs)
    norm = _normaliser(dirs)
    if stream is not None:
        print(summary_text(curves, optimal_returns(dirs), held_out=held_out_means(dirs)) + "\n", file=stream)
        if norm is not None:
            print(f"{norm.words}, mean over tasks:\n"
                  + summary_text(normalised_curves(curves, norm.score), quantity="mean score",
                                 held_out=held_out_means(dirs, f"held_out_{norm.tag}_mean")) + "\n", file=stream)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    where = setting(dirs, curves)
    written = [learning_curves(curves, out / "learning_curves.png", title=f"{where}: learning curves")]
    if norm is not None:            # Atari, MinAtar: the returns' scales differ by game (paper Figure 6)
        written.append(learning_curves(normalised_curves(curves, norm.score), out / f"learning_curves_{norm.tag}.png",
                                       title=f"{where}: {norm.words}", ylabel=f"mean {norm.words.split(' (')[0]} "
                                                                               "over tasks (95% CI over seeds)"))
    groups = mean_return_curves(curves)
    if any(c["variant"] for c in groups.values()):
        for strategy in dict.fromkeys(c["strategy"] for c in groups.values()):
            written.append(learning_curves(curves, out / f"learning_curves_{strategy}.png", strategy=strategy,
                                           title=f"{where}: {strategy}, learning curves"))
    if len(return_gaps(run_stats(curves))) >= 2:
        written.append(return_gap(curves, out / "return_gap.png", title=f"{where}: em - random_fixed"))
    if any(_beyond_the_paper(d) for d in dirs):
        groups = e_step_curves(dirs)
        if groups:
            written.append(e_step_costs(groups, out / "e_steps.png", title=f"{where}: E-step costs"))
    for d in dirs:
        if assignments is None or d.name in assignments:
            written.append(assignment_picture(curves, d.name, out / f"assignments_{d.name}.png",
                                              title=f"{where.split(', by ')[0]}, {d.name}"))
            if (d / "metrics" / "splits.parquet").exists():          # em.n_policies grow
                written.append(tree_picture(d, out / f"tree_{d.name}.png", title=f"{where.split(', by ')[0]}, {d.name}"))
    return written


def as_rgb(draw, *args) -> np.ndarray:
    """A picture as an HWC uint8 array (for TensorBoard): `draw(*args, file)` renders into memory."""
    import io

    from PIL import Image

    buf = io.BytesIO()
    draw(*args, buf)
    buf.seek(0)
    with Image.open(buf) as img:
        return np.asarray(img.convert("RGB"))


def _comparison(fig, ax, title: str, path) -> Path:
    """A comparison picture's axes, title, grid and legend; written to `path`."""
    ax.set_xlabel("training env steps")
    ax.set_ylabel("mean greedy return")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, Path(path))


def compare_curves(curves: dict[str, tuple[list[int], list[float]]], path, title: str) -> Path:
    """One picture of several learning curves (label -> env steps, mean return), e.g. this system against
    Stable-Baselines3 on one environment (`emcluster bench walker`)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, (steps, returns) in curves.items():
        ax.plot(steps, returns, marker=".", label=name)
    return _comparison(fig, ax, title, path)


def compare_bands(curves: dict[str, tuple[list[int], list[float], list[float]]], path, title: str) -> Path:
    """One picture of several mean learning curves with their 95% bands (label -> env steps, mean,
    half-width), e.g. this system against Stable-Baselines3 over seeds (`emcluster analyse walker`)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for (name, (steps, mean, half)), colour in zip(curves.items(), colours(len(curves))):
        _band(ax, np.asarray(steps), np.asarray(mean), np.asarray(half), name, colour)
    return _comparison(fig, ax, title, path)
