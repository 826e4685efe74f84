"""Weights & Biases (observe.wandb): one W&B run per training run, logged by the driver alone.

It receives what TensorBoard receives (observe/tensorboard.py's ScalarSink writes to both): every
scalar under the same tag, the assignment picture and `emcluster plot`'s pictures as images. Each
E-step, M-step, rule record and picture is one W&B history row carrying `env_steps`, which every
chart takes as its x axis, as TensorBoard does. The resolved config is the W&B run's config, and
the final returns go to its summary.

Resume. The W&B run's id and the next W&B step are kept in the run directory (wandb/run.json), the
step saved before each row is logged, so `--resume` continues the same W&B run (offline: the
segments `wandb sync` uploads into one run) and its steps keep increasing. W&B cannot delete rows
the way TensorBoard's purge_step hides events: the iterations after the last checkpoint that a
resumed run does again are logged again, at the same env_steps. Training is deterministic, so
they carry the same values (docs/metrics.md).
"""
from __future__ import annotations

import json
import secrets
import string
import sys
from pathlib import Path

import numpy as np

from emcluster_dist.config import ConfigError, WandbConfig
from emcluster_dist.observe.files import write_json_atomic

STATE = "run.json"


def _import_wandb():
    try:
        import wandb
    except ImportError:
        raise ConfigError("observe.wandb.mode: W&B needs the wandb package: pip install 'emcluster_dist[wandb]' "
                          "(or set observe.wandb.mode=off)") from None
    return wandb


def new_id() -> str:
    """A W&B run id: 8 lowercase letters and digits, as W&B draws its own (not from the run's seed:
    two runs of one config and seed are two W&B runs)."""
    alphabet = string.ascii_lowercase + string.digits
    return "".join(secrets.choice(alphabet) for _ in range(8))


def wandb_dir(run_dir: Path) -> Path:
    return Path(run_dir) / "wandb"


def read_state(run_dir: Path) -> dict | None:
    """The W&B run's id and next step, as the last segment of this run left them; None if none."""
    path = wandb_dir(run_dir) / STATE
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as e:
        raise ConfigError(f"observe.wandb: {path} cannot be read ({e}); remove it to start a new W&B run") from None


class WandbWriter:
    """SummaryWriter's add_scalar and add_image, as W&B history rows (one per `flush`)."""

    def __init__(self, cfg: WandbConfig, run_dir: Path, config: dict, resume: bool, stream=None):
        wandb = _import_wandb()
        self._wandb = wandb
        self.dir = wandb_dir(run_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        state = read_state(run_dir) if resume else None
        self.id = state["id"] if state else new_id()
        self._next = int(state["next_step"]) if state else 0
        self._row: dict = {}
        self._env_steps: int | None = None
        try:
            self.run = wandb.init(
                project=cfg.project, entity=cfg.entity, mode=cfg.mode, dir=str(run_dir), id=self.id,
                # offline, W&B ignores (and warns about) resume: the segments share the id, and
                # `wandb sync --append` joins them
                name=Path(run_dir).name, config=config, resume="allow" if cfg.mode == "online" else None,
                reinit="create_new",
                settings=wandb.Settings(console="off", silent=True, save_code=False, disable_git=True,
                                        disable_job_creation=True))
        except Exception as e:  # W&B's own errors (no login, no network in online mode)  # noqa: BLE001
            first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
            raise ConfigError(f"observe.wandb.mode={cfg.mode}: W&B could not start its run ({first})") from None
        self.run.define_metric("env_steps")
        self.run.define_metric("*", step_metric="env_steps")
        self._save()
        segment = Path(self.run.dir).parent           # wandb/offline-run-<time>-<id>/files
        upload = f"wandb sync --append {segment}" if state else f"wandb sync {segment}"
        where = f"offline in {segment}; upload with: {upload}" if cfg.mode == "offline" else f"online: {self.run.url}"
        print(f"W&B: run {self.id}{' (resumed)' if state else ''}, {where}", file=stream or sys.stdout)

    def _save(self) -> None:
        write_json_atomic(self.dir / STATE, {"id": self.id, "next_step": self._next})

    def add_scalar(self, tag: str, value: float, step: int) -> None:
        self._row[tag] = float(value)
        self._env_steps = int(step)

    def add_image(self, tag: str, rgb: np.ndarray, step: int, dataformats: str = "HWC") -> None:
        assert dataformats == "HWC", dataformats
        self._row[tag] = self._wandb.Image(np.asarray(rgb))
        self._env_steps = int(step)

    def flush(self) -> None:
        """Log what was written since the last flush as one row, at the next W&B step."""
        if not self._row:
            return
        row, self._row = {**self._row, "env_steps": self._env_steps}, {}
        step = self._next
        self._next += 1
        self._save()                            # before the row: a step is never logged twice
        self.run.log(row, step=step)

    def summary(self, values: dict) -> None:
        self.run.summary.update(values)

    def close(self) -> None:
        self.flush()
        self.run.finish()
