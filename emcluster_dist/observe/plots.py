"""`emcluster plot RUN_DIR...`: the paper's pictures from run directories (Figs. 2-4).

- `learning_curves.png`: per strategy, the mean over seeds of the mean return over tasks (of each
  task's assigned policy, at each E-step) against training env steps, with its 95% confidence band
  (observe.aggregate.mean_return_curves).
- `assignments_<run>.png`: per run, a panel per policy; at each E-step a dot per task the policy
  holds, at that task's row, coloured by the policy's return on it.

matplotlib with the Agg backend (no display needed).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from emcluster_dist.observe.aggregate import collect_curves, mean_return_curves

X_LABEL = "training env steps (summed over the run's policies; evaluation steps not counted)"


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_dirs_in(paths) -> list[Path]:
    """Run directories named, or found one level inside a named sweep directory."""
    out = []
    for p in map(Path, paths):
        if (p / "config.yaml").exists():
            out.append(p)
        elif p.is_dir():
            out.extend(sorted(d for d in p.iterdir() if (d / "config.yaml").exists()))
    return out


def learning_curves(curves: pa.Table, path, title: str | None = None):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.5), dpi=100)
    for strategy, c in mean_return_curves(curves).items():
        line, = ax.plot(c["env_steps"], c["mean"], label=f"{strategy} ({int(c['seeds'][0])} seeds)")
        half = np.where(np.isfinite(c["ci95"]), c["ci95"], 0.0)
        ax.fill_between(c["env_steps"], c["mean"] - half, c["mean"] + half, color=line.get_color(), alpha=0.2)
    ax.set_xlabel(X_LABEL, fontsize=8)
    ax.set_ylabel("mean greedy return over tasks (95% CI over seeds)")
    ax.set_title(title or "learning curves")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def assignment_picture(curves: pa.Table, run: str, path):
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
    fig, axes = plt.subplots(1, n, figsize=(2.2 * n + 1.5, 0.25 * len(tasks) + 1.8), dpi=100, sharey=True,
                             squeeze=False)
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
    axes[0, 0].set_yticks(range(len(tasks)), tasks, fontsize=7)
    axes[0, 0].set_ylim(-0.5, len(tasks) - 0.5)
    if scatter is not None:
        fig.colorbar(scatter, ax=axes[0, :].tolist(), label="greedy return of the assigned policy")
    fig.suptitle(f"{run}: tasks held by each policy at each E-step", fontsize=10)
    fig.savefig(path, bbox_inches="tight")
    plt.close(fig)
    return path


def plot(paths, out: Path) -> list[Path]:
    """Every picture of the runs in `paths` into `out`; the paths written."""
    dirs = run_dirs_in(paths)
    if not dirs:
        raise FileNotFoundError(f"no run directory in {', '.join(map(str, paths))}")
    curves = collect_curves(dirs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = [learning_curves(curves, out / "learning_curves.png")]
    for d in dirs:
        written.append(assignment_picture(curves, d.name, out / f"assignments_{d.name}.png"))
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
