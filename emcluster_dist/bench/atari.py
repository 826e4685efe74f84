"""`emcluster bench atari`: frames/s of a batched evaluator actor (several games at once, IQN acting
in bfloat16 and in float32), the same Evaluator in-process, and raw single-environment ALE with the
same preprocessing; a collector actor feeding a frame replay actor; bf16/float32 action agreement;
IQN updates/s (CPU, GPU)."""

from __future__ import annotations

import math
import statistics
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist import precision
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def _greedy_agreement(cfg, task_set, states: list[tuple[int, np.ndarray]]) -> tuple[float, int]:
    """Share of `states` (task, frame stack) on which bfloat16 and float32 acting choose the same
    greedy action (the same weights and quantile fractions), and how many states."""
    from emcluster_dist.algorithms import make_algorithm

    a32 = make_algorithm(cfg.algorithm, task_set, seed=0)
    a16 = make_algorithm(cfg.algorithm, task_set, seed=0, inference_dtype="bfloat16")
    tasks = np.array([t for t, _ in states])
    obs = np.stack([o for _, o in states])
    same = 0
    for lo in range(0, len(states), 64):
        rows = slice(lo, lo + 64)
        same += int((a32.act_batch(obs[rows], tasks[rows], False, np.random.default_rng(lo))
                     == a16.act_batch(obs[rows], tasks[rows], False, np.random.default_rng(lo))).sum())
    return same / len(states), len(states)


N_SAMPLES = (8, 16, 32, 64)        # the quantile samples N = N' bench atari times the IQN update at


def _iqn_updates_per_s(a, task_set, ring, rng, device: str, timed: int = 5) -> float:
    """IQN updates/s of algorithm config `a` on `device`, on batches sampled from frame ring `ring`
    (one untimed update first: allocation, and CUDA's start)."""
    import torch

    from emcluster_dist.algorithms import make_algorithm

    algo = make_algorithm(a, task_set, seed=0, device=device)
    batches = [ring.sample(a.batch_size, a.n_step, a.gamma, rng) for _ in range(timed + 1)]
    algo.learn(batches[0], rng)
    start = time.perf_counter()
    for b in batches[1:]:
        algo.learn(b, rng)
    if device == "cuda":
        torch.cuda.synchronize()
    return timed / (time.perf_counter() - start)


def atari(args) -> int:
    """Evaluator frames/s: (a) a batched evaluator actor acting in bfloat16 (a policy's E-step as a queue on its
    slots, runtime.eval_batch queue), (af) the same in fixed batches, (a32) acting in float32,
    (b) the bfloat16 Evaluator in-process, (c) raw single-environment ALE with the same preprocessing and
    random actions; (d) a collector actor feeding a frame replay actor; bf16/float32 action agreement on
    the frames (c) played; IQN updates/s (CPU, GPU)."""
    import torch

    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.evaluator import Evaluator
    from emcluster_dist.frame_replay import FrameRing
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.benchmarks import AtariProbe
    from emcluster_dist.tasks import envs_per_actor
    from emcluster_dist.tasks.batch import make_batch_env
    from emcluster_dist.types import PolicyState

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    path = args.config or "atari12"
    # each pair plays whole episodes until `steps` agent steps, an episode cut at `steps`; one evaluator
    # plays a policy's whole E-step (all the config's games) as a queue on its slots (runtime.eval_batch
    # queue, unless --set says otherwise), and (af) again in fixed batches of envs_per_actor games
    over = ["runtime.eval_batch=queue", *args.set, f"em.eval_steps={args.steps}", f"tasks.max_episode_steps={args.steps}"]
    cfg, task_set = load_config(path, [*over, "runtime.inference_dtype=bfloat16"])
    cfg32 = config_mod.load(path, [*over, "runtime.inference_dtype=float32"])
    cfg_fixed = config_mod.load(path, [*over, "runtime.inference_dtype=bfloat16", "runtime.eval_batch=fixed"])
    # the collector acts in the config's own precision, as a run's does (auto: float32 on a CPU that
    # emulates bfloat16, where a bfloat16 collector played at a fifth of the speed: docs/scaling.md)
    collecting = config_mod.load(path, over)
    if cfg.algorithm.kind != "iqn":
        raise UsageError(f"bench atari: needs algorithm.kind iqn, got {cfg.algorithm.kind}")
    skip, n_envs = cfg.tasks.frame_skip, envs_per_actor(cfg)
    games = list(range(len(task_set.names)))
    state = make_algorithm(cfg.algorithm, task_set, seed=0).get_state()
    print(f"Atari benchmark: a policy's E-step of {len(games)} games ({', '.join(task_set.names[g] for g in games)}) "
          f"on {n_envs} environments per evaluator (runtime.eval_batch {cfg.runtime.eval_batch}), whole episodes until "
          f"{args.steps:,} agent steps ({skip} frames each) per game, "
          f"IQN K={cfg.algorithm.num_quantile_samples}, width {cfg.algorithm.width:g}, torch threads "
          f"{cfg.algorithm.torch_threads}, median of {args.repeats}")
    auto = precision.choose("auto", "cuda" if cfg.runtime.evaluator_gpus > 0 else "cpu")
    print(f"runtime.inference_dtype auto picks {auto.dtype} for these evaluators ({auto.why}); both are measured: "
          "(a) bfloat16, (a32) float32")
    rates: dict[str, list[float]] = {k: [] for k in ("a", "af", "a32", "b", "c", "d")}
    sample_s: list[float] = []
    frames: list[tuple[int, np.ndarray]] = []
    # the collector acts as at the end of the epsilon schedule (epsilon_end), on game 0 only
    a = cfg.algorithm
    acting = make_algorithm(a, task_set, seed=0).acting_state()
    acting = PolicyState(acting.arrays, {"env_steps": a.min_replay + a.epsilon_decay_steps, "updates": 0})
    only_game_0 = np.array([0] + [1] * (len(task_set.names) - 1))
    local = Evaluator(cfg)
    raw = make_batch_env(task_set, "eval", 1)
    rng = np.random.default_rng(0)

    played_b: list = []                  # (b)'s last results: each game's steps against the budget

    def timed_eval(evaluate, keep: list | None = None) -> float:
        start = time.perf_counter()
        results = evaluate()
        if keep is not None:
            keep[:] = results
        return sum(r.steps for r in results) * skip / (time.perf_counter() - start)

    # rows per forward pass of (b): each game plays whole episodes until --steps, one after another,
    # so the slots of games that are done idle while the slowest game's last episode runs on
    forward_rows: list[int] = []
    act_batch = local.algo.act_batch

    def counted(obs, tasks, explore, stream):
        forward_rows.append(len(tasks))
        return act_batch(obs, tasks, explore, stream)

    local.algo.act_batch = counted

    rows = [k for k in (1, 2, 4, 8) if k <= len(task_set.names)]
    by_rows = {k: config_mod.load(path, [*over, f"runtime.envs_per_actor={k}"]) for k in rows}
    fresh_s: list[float] = []
    local_s: list[float] = []            # drawn in the replay's own process, one per update (replay.actor false)
    rows_rate: dict[int, list[float]] = {k: [] for k in rows}

    def stage(label: str, line: str) -> None:
        print(f"  {label}: {line}", flush=True)

    cluster.connect(cfg.runtime)
    try:
        probe = AtariProbe(cfg, cfg32, task_set, state, acting, by_rows, {"fixed": cfg_fixed}, collecting)
        for repeat in range(args.repeats + 1):            # the first round warms up (envs built, code paths hot)
            label = "warm-up" if repeat == 0 else f"repeat {repeat}"
            got = {}
            for key, what, run in (("a", "(a) evaluator actor, bfloat16", lambda: probe.evaluate("bfloat16", repeat, games)),
                                   ("af", "(af) the same, eval_batch fixed", lambda: probe.evaluate("fixed", repeat, games)),
                                   ("a32", "(a32) evaluator actor, float32", lambda: probe.evaluate("float32", repeat, games)),
                                   ("b", "(b) bfloat16 Evaluator in-process", lambda: local.evaluate(repeat, 0, state, games))):
                forward_rows.clear()
                got[key] = timed_eval(run, played_b if key == "b" else None)
                stage(label, f"{what}: {got[key]:.0f} frames/s")
            start, played = time.perf_counter(), 0
            for game in games:
                obs = raw.reset(0, game, repeat)
                for _ in range(args.steps):
                    if repeat == 0 and len(frames) < 256 * (game + 1) and rng.random() < 0.25:
                        frames.append((game, obs))
                    obs, _, term, trunc = raw.step(np.array([0]), rng.integers(task_set.action_counts[game], size=1))
                    obs = obs[0]
                    played += 1
                    if term[0] or trunc[0]:
                        obs = raw.reset(0, game, None)
            got["c"] = played * skip / (time.perf_counter() - start)
            stage(label, f"(c) raw ALE: {got['c']:.0f} frames/s")
            start = time.perf_counter()
            collected = probe.collect(repeat, only_game_0, args.steps)
            got["d"] = collected.steps * skip / (time.perf_counter() - start)
            stage(label, f"(d) collector -> frame replay actor: {got['d']:.0f} frames/s")
            # a learner's batches from the frame replay actor (stacks rebuilt there, shipped here): built in
            # arrays the actor reuses (sample, what learners get) and, as before, in fresh ones (draw)
            if repeat == 0:
                # a ring of a run's size: up to 100,000 rows (700 MB at 84 x 84), not the few rows (d) played
                filled = probe.fill_replay(min(cfg.algorithm.buffer_capacity, 100_000) - args.steps,
                                           task_set.observation_space.shape[1:])
                stage(label, f"frame replay filled to {filled:,} rows for the batches")
            calls: dict[bool, list[float]] = {False: [], True: []}
            for call in range(8):                          # alternating, the median of each
                for fresh in (False, True):
                    start = time.perf_counter()
                    fetched = probe.sample(0, 100 * repeat + call, fresh=fresh)
                    calls[fresh].append((time.perf_counter() - start) / cfg.replay.prefetch if fetched else math.nan)
            sample_s.append(statistics.median(calls[False]))
            fresh_s.append(statistics.median(calls[True]))
            local_s.append(probe.in_process_s(0, repeat))
            stage(label, f"replay batches: {1 / sample_s[-1]:.0f}/s (reused arrays), {1 / fresh_s[-1]:.0f}/s "
                         f"(fresh arrays, the allocation of before); {1 / local_s[-1]:.0f}/s in the replay's own "
                         "process (replay.actor false)")
            # the batched evaluator at 1, 2, 4, 8 rows (games played together), in the auto precision
            for k in rows:
                rate = timed_eval(lambda: probe.evaluate_rows(k, repeat, list(range(k))))
                stage(label, f"evaluator at {k} row{'s' if k > 1 else ''} ({auto.dtype}): {rate:.0f} frames/s")
                if repeat:
                    rows_rate[k].append(rate)
            if repeat:
                for k, v in got.items():
                    rates[k].append(v)
        probe.close()
    finally:
        cluster.shutdown()
    med = {k: statistics.median(v) for k, v in rates.items()}
    print(f"(a)   batched evaluator actor, IQN acting in bfloat16: {med['a']:8.0f} frames/s")
    print(f"(af)  the same in fixed batches of {n_envs} games:        {med['af']:8.0f} frames/s  (runtime.eval_batch fixed)")
    print(f"(a32) batched evaluator actor, IQN acting in float32:  {med['a32']:8.0f} frames/s")
    print(f"(b)   the bfloat16 Evaluator in-process:               {med['b']:8.0f} frames/s")
    print(f"(c)   raw single-env ALE + preprocessing, random acts: {med['c']:8.0f} frames/s")
    print(f"(d)   collector actor -> frame replay actor:           {med['d']:8.0f} frames/s  (epsilon "
          f"{cfg.algorithm.epsilon_end:g}, acting in {precision.choose(collecting.runtime.inference_dtype, 'cpu').dtype}"
          f" as a run's collector does; d/c = {med['d'] / med['c']:.2f})")
    rows_med = {k: statistics.median(v) for k, v in rows_rate.items()}
    print(f"evaluator ({auto.dtype}, the auto choice) by rows played together: " + ", ".join(
        f"{k}: {v:.0f}" for k, v in rows_med.items()) + " frames/s ("
        + ", ".join(f"{k}: {v / k:.0f}" for k, v in rows_med.items()) + " per row)")
    batch_s, fresh = statistics.median(sample_s[1:]), statistics.median(fresh_s[1:])
    print(f"a batch of {cfg.algorithm.batch_size} from the frame replay actor (stacks rebuilt, shipped, "
          f"{cfg.replay.prefetch} per call, median of 8 calls): {batch_s * 1e3:.2f} ms, {1 / batch_s:.0f} batches/s; "
          f"in fresh arrays (the allocation of before): {fresh * 1e3:.2f} ms, {1 / fresh:.0f} batches/s (x{fresh / batch_s:.2f}; "
          "target >= 1,000 batches/s)")
    in_learner = statistics.median(local_s[1:])
    print(f"a batch drawn in the learner's own process (replay.actor false: no Ray copy, one per update, median of "
          f"{args.repeats} x 200): {in_learner * 1e3:.2f} ms, {1 / in_learner:.0f} batches/s")
    print(f"a/c = {med['a'] / med['c']:.2f}   af/c = {med['af'] / med['c']:.2f}   a32/c = {med['a32'] / med['c']:.2f}"
          f"   a/a32 = {med['a'] / med['a32']:.2f}   a/b = {med['a'] / med['b']:.2f}   (target a/c >= 0.75)")
    rows_b, per_game = np.array(forward_rows), [r.steps for r in played_b]
    lane = math.ceil(local.n_envs / 2) if hasattr(local.env, "send") and local.n_envs > 1 else local.n_envs
    print(f"(b)'s slots, last repeat: {rows_b.mean():.2f} rows a forward pass of at most {lane} (a lane), "
          f"{np.mean(rows_b < lane):.0%} of the passes short, {sum(per_game) / max(1, rows_b.sum()):.1%} of the "
          f"steps played counted (the rest: episodes played ahead and dropped); each game's whole episodes "
          f"until {args.steps:,} steps took {min(per_game):,} to {max(per_game):,} (a game's last episode runs "
          "on past the budget: fixed batches idle their other slots meanwhile)")
    share, n = _greedy_agreement(cfg, task_set, frames)
    print(f"bfloat16 and float32 choose the same greedy action on {share:.1%} of {n:,} frames of (c)'s play "
          f"(untrained weights, seed 0; target >= 99%)")

    # learner updates per second on batches sampled from a filled frame ring
    ring = FrameRing(4096, task_set.observation_space.shape[1:], task_set.observation_space.shape[0])
    obs = raw.reset(0, 0, 0)
    for t in range(3000):
        nxt, reward, term, trunc = raw.step(np.array([0]), rng.integers(task_set.action_counts[0], size=1))
        ring.add(obs, 0, float(reward[0]), nxt[0], bool(term[0]), bool(trunc[0]))
        obs = raw.reset(0, 0, None) if term[0] or trunc[0] else nxt[0]
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    updates = {device: _iqn_updates_per_s(cfg.algorithm, task_set, ring, rng, device) for device in devices}
    for device in devices:
        print(f"IQN updates/s on {device}: {updates[device]:.2f} (batch {cfg.algorithm.batch_size}, "
              f"N = N' = {cfg.algorithm.num_tau_samples}/{cfg.algorithm.num_tau_prime_samples})")
    # N, not the convolutions, sets the update's cost: the quantile embedding multiplies the torso's
    # features by each of the N samples before the 512-unit layer
    for device in devices:
        by_n = {n: _iqn_updates_per_s(replace(cfg.algorithm, num_tau_samples=n, num_tau_prime_samples=n),
                                      task_set, ring, rng, device) for n in N_SAMPLES}
        print(f"IQN updates/s on {device} by N = N' (batch {cfg.algorithm.batch_size}, K = "
              f"{cfg.algorithm.num_quantile_samples}): " + ", ".join(f"{n}: {v:.2f}" for n, v in by_n.items())
              + f"  ({N_SAMPLES[0]} / {N_SAMPLES[-1]} = {by_n[N_SAMPLES[0]] / by_n[N_SAMPLES[-1]]:.2f})")
    if args.rates:
        from emcluster_dist.costmodel import Rates
        from emcluster_dist.observe.files import write_json_atomic

        auto_rate = med["a"] if auto.dtype == "bfloat16" else med["a32"]
        write_json_atomic(Path(args.rates), asdict(Rates(str(path), auto_rate / skip, med["c"] / skip, med["d"] / skip,
                                                         updates["cpu"], batch_s, updates.get("cuda"),
                                                         {str(k): v / skip for k, v in rows_med.items()})))
        print(f"rates written to {args.rates} (emcluster bench plan CONFIG --rates {args.rates})")
    return 0
