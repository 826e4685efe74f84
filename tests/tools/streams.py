"""Dump a run's streams (every E-step's returns and assignment, evaluation cost, soft weights, every
M-step's env steps, episodes and update metrics, the final parameters) for comparing two commits
bit for bit: a refactor that claims to preserve behaviour must leave these unchanged.

    python tests/tools/streams.py dump OUT.pkl     # every case below, in-process, two at a time
    python tests/tools/streams.py compare A.pkl B.pkl

The runs are in-process (runtime.inline: the same Evaluator and Learner classes the Ray actors
wrap), so they are exactly reproducible; wall-clock figures are left out.
"""
from __future__ import annotations

import hashlib
import multiprocessing
import os
import pickle
import sys


os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np

CONFIGS = {
    "grid": ("corner_grid", ["em.iterations=30"]),
    "chain": ("chain", ["em.iterations=30"]),
    "pendulum": ("pendulum_reduced", ["em.iterations=3", "em.steps_per_m_step=2500", "em.n_policies=3"]),
    "atari": ("atari_smoke", ["runtime.collectors=0"]),
}
OPTIONS = {
    "plain": [],
    "racing": ["em.e_step=racing", "em.eval_episodes=20"],
    "soft": ["em.assignment=soft", "em.task_sampling=uniform"],
    "auto": ["em.n_policies=auto", "em.max_policies=4"],
}


def cases() -> list[tuple[str, str, list[str]]]:
    out = []
    for cname, (path, over) in CONFIGS.items():
        for oname, extra in OPTIONS.items():
            if cname == "atari" and oname == "racing":
                extra = ["em.e_step=racing"]             # a step budget: rounds of racing_share
            if cname == "pendulum" and oname == "racing":
                extra = ["em.e_step=racing", "em.eval_episodes=12"]
            out.append((f"{cname}/{oname}", path, [*over, *extra]))
    return out


class Recorder:
    """An Observer (every method the driver has called on one, old and new) that keeps the streams."""

    def __init__(self):
        self.events = []

    def e_step(self, iteration, loop, returns, assignment, wall_s, cost):
        self.events.append(("e", iteration, loop.env_steps, loop.eval_steps, returns.copy(), assignment.copy(),
                            (cost.spent, cost.full)))

    def soft_weights(self, iteration, loop, weights):
        self.events.append(("w", iteration, weights.copy()))

    def record(self, iteration, loop, key, value):
        self.events.append(("r", iteration, key, np.array(value, copy=True)))

    def split(self, iteration, loop, event):
        self.events.append(("s", iteration, event))

    def m_step(self, iteration, loop, results, wall_s):
        self.events.append(("m", iteration, [(r.policy, r.env_steps, r.episodes, r.mean_episode_return,
                                              {k: v for k, v in r.metrics.items() if not k.endswith("_per_s")})
                                             for r in results]))

    def checkpoint(self, loop, states):
        pass

    def finish(self, summary):
        self.events.append(("s", {k: v for k, v in summary.items() if k != "wall_time_s"}))


def _params_digest(states) -> str:
    h = hashlib.sha256()
    for s in states:
        for k in sorted(s.arrays):
            h.update(k.encode())
            h.update(np.ascontiguousarray(s.arrays[k]).tobytes())
        h.update(repr(sorted(s.counters.items())).encode())
    return h.hexdigest()


def run_case(case):
    name, path, overrides = case
    import torch

    torch.set_num_threads(1)
    from emcluster_dist import config as config_mod
    from emcluster_dist.driver import Driver
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    cfg = config_mod.load(path, overrides)
    task_set = make_task_set(cfg.tasks)
    rec = Recorder()
    try:
        from emcluster_dist.em import policies_of
        n = policies_of(cfg.em, len(task_set.names))
    except ImportError:                       # before em/rules.py
        from emcluster_dist.driver import build_strategy
        n = build_strategy(cfg, len(task_set.names)).n_policies
    workers = InlineWorkers(cfg, n)
    Driver(cfg, task_set.names, workers, rec).run()
    rec.events.append(("p", _params_digest(workers.get_states())))
    print(f"  {name}: {sum(e[0] == 'e' for e in rec.events)} E-steps", flush=True)
    return name, rec.events


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype.kind == b.dtype.kind and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, float) and isinstance(b, float):
        return (a == b) or (np.isnan(a) and np.isnan(b))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return a == b


def _normal(events):
    """Soft weights as the generic record they became ('w' and ('r', 'em/weight') are the same event);
    the summary without the held-out score (added after the last E-step: it changes nothing before)."""
    out = [("r", e[1], "em/weight", e[2]) if e[0] == "w" else e for e in events]
    return [("s", {k: v for k, v in e[1].items() if not k.startswith("held_out")}) if e[0] == "s" else e for e in out]


def main(argv) -> int:
    if argv[:1] == ["dump"]:
        with multiprocessing.get_context("spawn").Pool(2) as pool:
            got = dict(pool.map(run_case, cases(), chunksize=1))
        with open(argv[1], "wb") as f:
            pickle.dump(got, f)
        print(f"{len(got)} cases written to {argv[1]}")
        return 0
    if argv[:1] == ["compare"]:
        a, b = (pickle.load(open(p, "rb")) for p in argv[1:3])
        bad = 0
        for name in sorted(set(a) | set(b)):
            ea, eb = _normal(a.get(name, [])), _normal(b.get(name, []))
            same = _same(ea, eb)
            n_e = sum(e[0] == "e" for e in ea)
            n_m = sum(len(e[2]) for e in ea if e[0] == "m")
            print(f"{name:<18} {'same' if same else 'DIFFERENT'}  ({n_e} E-steps, {n_m} M-step results, "
                  f"{len(ea)} events)")
            bad += not same
        print("all the same" if not bad else f"{bad} cases differ")
        return 1 if bad else 0
    print(__doc__)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
