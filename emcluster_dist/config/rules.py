"""The rules that span sections (each section checks itself: its `check()`), in one small place."""
from __future__ import annotations

from typing import TYPE_CHECKING

from emcluster_dist.config.fields import ConfigError

if TYPE_CHECKING:
    from emcluster_dist.config import Config

ONLINE = ("tabular_q",)          # algorithms that learn from each step as it comes: no replay, no torch


def inexact_resume(cfg: Config) -> list[str]:
    """What keeps a resume of this run from reproducing the uninterrupted run, one phrase each (none:
    a resume is exact; docs/fault-tolerance.md)."""
    out = []
    if cfg.algorithm.kind not in ONLINE and not cfg.replay.persist:
        out.append("replay.persist is off (a resumed or replaced replay starts empty and warms up again)")
    if cfg.runtime.collectors and cfg.runtime.collector_order == "arrival":
        out.append("runtime.collector_order is arrival (collectors' rounds meet the updates as timing has it)")
    return out


def check_across(cfg: Config) -> None:
    a, r = cfg.algorithm, cfg.runtime
    if cfg.replay.persist is None:
        # the default, resolved once here so that config.yaml says it: the replay on disk wherever there
        # is a replay actor to write it, and so a resume that is exact (docs/fault-tolerance.md)
        cfg.replay.persist = bool(cfg.replay.actor and a.kind not in ONLINE)
    if r.learner_gpus > 0 and a.kind in ONLINE:
        raise ConfigError(f"runtime.learner_gpus: {a.kind} runs on the CPU; set it to 0")
    if r.collectors and not (cfg.replay.actor and a.kind not in ONLINE):
        raise ConfigError("runtime.collectors: collectors feed a replay actor; they need a replay-based algorithm "
                          "and replay.actor")
    if a.kind in ONLINE:
        if r.evaluator_gpus > 0:
            raise ConfigError(f"runtime.evaluator_gpus: {a.kind} runs on the CPU; set it to 0")
        if r.inference_dtype not in ("auto", "float32"):
            raise ConfigError(f"runtime.inference_dtype: {a.kind} has no precision to choose; {r.inference_dtype} "
                              "is for torch algorithms")
    if r.eval_batch != "fixed" and cfg.em.eval_steps is None:
        raise ConfigError(f"runtime.eval_batch: {r.eval_batch} sizes step-budget E-steps; set em.eval_steps "
                          "(or keep fixed)")
    torso = getattr(a, "torso", None)
    if torso is not None and (torso == "minatar") != (cfg.tasks.kind == "minatar"):
        want = "minatar" if cfg.tasks.kind == "minatar" else "nature"
        raise ConfigError(f"algorithm.torso: {torso} does not fit tasks.kind {cfg.tasks.kind}; set it to {want}")
    if r.inference_dtype == "float16":
        players = [("evaluator_gpus", r.evaluator_gpus),
                   ("collector_gpus", r.collector_gpus) if r.collectors else ("learner_gpus", r.learner_gpus)]
        cpu = [key for key, gpus in players if gpus <= 0]
        if cpu:
            raise ConfigError(f"runtime.inference_dtype: float16 acting needs CUDA, but runtime.{cpu[0]} is 0 "
                              "(bfloat16 is the CPU's reduced precision)")
