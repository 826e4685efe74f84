"""`emcluster bench ...`: measurements that print their figures (docs/results.md).

learner: TD3 env steps/s (updates included) of (a) a learner actor with its
       replay actor on Ray, (b) the same Learner in a bare in-process loop,
       (c) Stable-Baselines3 TD3 with the same sizes; with the ratios a/b, a/c.

estep: the config's E-step on Ray, batched with 1 and 2 evaluators and one
       environment at a time with 2, measured side by side (alternating) on the
       same policies, next to the batched E-step in-process.
seeds: whole runs on Ray over several seeds and strategies: clustering found,
       per-task return against the optimum, env steps, wall time.
envs:  env steps/s of each custom BipedalWalker task against stock
       BipedalWalker-v3, interleaved; the lowest ratio.
atari: frames/s of a batched evaluator actor (several games at once, IQN acting
       in bfloat16 and in float32), the same Evaluator in-process, and raw
       single-environment ALE with the same preprocessing; a collector actor
       feeding a frame replay actor; bf16/float32 action agreement; IQN
       updates/s (CPU, GPU).
"""
from __future__ import annotations

import io
import json
import math
import statistics
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from emcluster_dist import config as config_mod
from emcluster_dist import precision
from emcluster_dist.em import build_strategy, policies_of
from emcluster_dist.em import STRATEGIES
from emcluster_dist.analyse import SEED_HEADER, references, seed_line, seed_row, seed_table
from emcluster_dist.runner import load_config, replay_segments_of
from emcluster_dist.types import RunError, UsageError


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def estep(args) -> int:
    """The config's E-step on Ray: batched play (runtime.envs_per_actor) with 1 and 2 evaluators, one
    environment at a time with 2 evaluators, and batched in-process; alternating, on the same policies."""
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.runtime.pool import ActorPool
    from emcluster_dist.runtime.ray_workers import RayWorkers
    from emcluster_dist.tasks import envs_per_actor

    if args.repeats < 1:
        raise UsageError("--repeats: must be >= 1")
    args.config = args.config or "corner_grid"
    # a benchmark keeps no run directory: nothing to resume, so no replay on disk (replay.persist)
    cfg, task_set = load_config(args.config, [*args.set, "runtime.evaluators=5", "replay.persist=false"])
    single = config_mod.load(args.config, [*args.set, "runtime.evaluators=5", "runtime.envs_per_actor=1",
                                           "replay.persist=false"])
    strategy = build_strategy(cfg.em, len(task_set.names), cfg.seed)
    n, pairs = strategy.n_policies, strategy.pairs()
    cluster.connect(cfg.runtime)
    try:
        workers = RayWorkers.start(cfg, n)
        try:
            trained = cfg.em.steps_per_m_step * n <= 50_000
            if trained:     # one M-step first, so that the policies are not all the same untrained one
                workers.train(0, np.arange(len(task_set.names)) % n)
            inline = InlineWorkers(cfg, n)
            inline.set_states(workers.get_states())
            # two of the five evaluators become one-environment-at-a-time evaluators, with the same CPU share
            workers.remove(workers.evaluators[3:])
            ones = workers.add_evaluators(single, 2, "one-env")
            pools = {"1": ActorPool(workers.evaluators[:1]), "2": ActorPool(workers.evaluators[1:3]),
                     "one-env": ActorPool(ones)}
            results = inline.evaluate(1, pairs)
            steps = sum(r.steps for r in results)
            b = envs_per_actor(cfg)
            print(f"E-step benchmark: {task_set.kind}, {len(task_set.names)} tasks, strategy {cfg.em.strategy}, "
                  f"{len(pairs)} pairs, {steps:,} evaluation steps, {b} environments per evaluator, "
                  f"{'policies after one M-step' if trained else 'untrained policies (the M-step is long)'}; "
                  f"median of {args.repeats} E-steps per setting, alternating")
            times: dict[str, list[float]] = {"inline": [], **{k: [] for k in pools}}
            for pool in pools.values():      # warm-up: envs built, code paths hot
                workers.pool = pool
                workers.evaluate(1, pairs)
            for _ in range(args.repeats):
                times["inline"].append(_timed(lambda: inline.evaluate(1, pairs)))
                for key, pool in pools.items():
                    workers.pool = pool
                    times[key].append(_timed(lambda: workers.evaluate(1, pairs)))
        finally:
            workers.close()
    finally:
        cluster.shutdown()
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{'setting':<44} {'wall time':>10} {'eval steps/s':>13}")
    for key, label in (("inline", f"batched ({b} envs), in-process"), ("1", f"batched ({b} envs), 1 evaluator"),
                       ("2", f"batched ({b} envs), 2 evaluators"), ("one-env", "one env at a time, 2 evaluators")):
        print(f"{label:<44} {med[key] * 1e3:>8.1f}ms {steps / med[key]:>13,.0f}")
    print(f"one env at a time / batched, 2 evaluators: {med['one-env'] / med['2']:.2f}x the wall time   "
          f"1 / 2 evaluators (batched): {med['1'] / med['2']:.2f}")
    return 0


def seeds(args) -> int:
    from emcluster_dist.runner import train
    from emcluster_dist.observe.files import write_json_atomic
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if args.seeds < 1:
        raise UsageError("--seeds: must be >= 1")
    args.config = args.config or "corner_grid"
    strategies = args.strategies.split(",") if args.strategies else [None]
    for s in strategies:
        if s is not None and s not in STRATEGIES:
            raise UsageError(f"--strategies: unknown strategy {s!r} (known: {', '.join(STRATEGIES)})")
    base, task_set = load_config(args.config, args.set)
    out = Path(args.out) if args.out else Path("runs") / f"bench-seeds-{time.strftime('%Y%m%d-%H%M%S')}"
    optimal, truth = references(task_set)
    cluster.connect(base.runtime)
    rows = []
    try:
        print(f"seeds benchmark: {task_set.kind}, {args.seeds} seeds, runs in {out}")
        print(SEED_HEADER)
        for strategy in strategies:
            extra = [f"em.strategy={strategy}"] if strategy else []
            for seed in range(args.seeds):
                cfg, _ = load_config(args.config, [*args.set, *extra, f"seed={seed}", "observe.tensorboard=false"])
                n = policies_of(cfg.em, len(task_set.names))
                run_dir = out / f"{cfg.em.strategy}-seed{seed}"
                workers = RayWorkers.start(cfg, n, replay_segments=replay_segments_of(cfg, run_dir))
                try:
                    summary = train(cfg, task_set, run_dir, resume=False,
                                    stream=io.StringIO(), workers=workers)
                finally:
                    workers.close()
                row = seed_row(cfg.em.strategy, seed, summary, optimal, truth)
                rows.append(row)
                print(seed_line(row), flush=True)
        print()
        print("\n".join(seed_table(rows, truth)))
        write_json_atomic(out / "bench.json", rows)
        print(f"rows: {out / 'bench.json'}")
    finally:
        cluster.shutdown()
    return 0


def _sb3_steps_per_s(cfg, steps: int, seed: int) -> float:
    """Stable-Baselines3 TD3 on Pendulum-v1 with the config's sizes; steps/s after its warm-up."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

    a = cfg.algorithm
    torch.set_num_threads(a.torch_threads)
    env = gym.make("Pendulum-v1")
    half_range = float(env.action_space.high[0])
    model = SB3TD3("MlpPolicy", env, learning_rate=a.lr, buffer_size=a.buffer_capacity, batch_size=a.batch_size,
                   learning_starts=a.warmup_steps, tau=a.tau, gamma=a.gamma, train_freq=1,
                   gradient_steps=max(1, round(a.update_rate)), policy_delay=a.policy_delay,
                   target_policy_noise=a.target_noise * half_range, target_noise_clip=a.noise_clip * half_range,
                   action_noise=NormalActionNoise(np.zeros(1), np.full(1, a.exploration_noise * half_range)),
                   policy_kwargs={"net_arch": list(a.hidden)}, seed=seed, device="cpu", verbose=0)
    model.learn(a.warmup_steps + 200)                      # past its warm-up, as the others are
    start = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    return steps / (time.perf_counter() - start)


def learner(args) -> int:
    from emcluster_dist.learner import Learner
    from emcluster_dist.runtime import cluster
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    try:
        import stable_baselines3  # noqa: F401
        have_sb3 = True
    except ImportError:
        have_sb3 = False
    overrides = ["tasks.lengths=[1.0]", "em.strategy=single", "runtime.evaluators=1", *args.set,
                 "replay.persist=false"]                # no run directory: nothing on disk to resume
    cfg, _ = load_config(args.config or "pendulum", overrides)
    if cfg.algorithm.kind != "td3":
        raise UsageError(f"bench learner: needs algorithm.kind td3, got {cfg.algorithm.kind}")
    warm = config_mod.load(args.config or "pendulum",
                           [*overrides, f"em.steps_per_m_step={cfg.algorithm.warmup_steps + 200}"])
    assignment = np.zeros(1, dtype=np.int64)
    print(f"learner benchmark: TD3 {cfg.algorithm.hidden}, batch {cfg.algorithm.batch_size}, "
          f"{cfg.algorithm.update_rate:g} updates per step, {args.steps:,} timed steps after a "
          f"{cfg.algorithm.warmup_steps:,}-step warm-up, torch threads {cfg.algorithm.torch_threads}, "
          f"median of {args.repeats}, the three interleaved")
    rates: dict[str, list[float]] = {"a": [], "b": [], "c": []}
    cluster.connect(cfg.runtime)
    try:
        for repeat in range(args.repeats):
            workers = RayWorkers.start(warm, 1)
            try:
                workers.train(0, assignment)                 # warm-up: fills replay, first updates
                start = time.perf_counter()
                steps = workers.train_one(0, 1, assignment, args.steps).env_steps
                rates["a"].append(steps / (time.perf_counter() - start))
            finally:
                workers.close()
            bare = Learner(warm, 0)
            bare.train(0, assignment)
            start = time.perf_counter()
            steps = bare.train(1, assignment, args.steps).env_steps
            rates["b"].append(steps / (time.perf_counter() - start))
            if have_sb3:
                rates["c"].append(_sb3_steps_per_s(cfg, args.steps, seed=repeat))
            print(f"  repeat {repeat}: a {rates['a'][-1]:.0f}  b {rates['b'][-1]:.0f}  "
                  f"c {rates['c'][-1]:.0f}" if have_sb3 else
                  f"  repeat {repeat}: a {rates['a'][-1]:.0f}  b {rates['b'][-1]:.0f}", flush=True)
    finally:
        cluster.shutdown()
    med = {k: statistics.median(v) for k, v in rates.items() if v}
    print(f"(a) learner actor + replay actor on Ray: {med['a']:8.1f} env steps/s")
    print(f"(b) same TD3, bare in-process loop:      {med['b']:8.1f} env steps/s")
    if have_sb3:
        print(f"(c) Stable-Baselines3 TD3, Pendulum-v1:  {med['c']:8.1f} env steps/s")
    print(f"a/b = {med['a'] / med['b']:.2f}   (target >= 0.9)")
    if have_sb3:
        print(f"a/c = {med['a'] / med['c']:.2f}   (target >= 1.5)")
    else:
        print("a/c: Stable-Baselines3 is not installed (make install installs it: requirements/dev.lock)")
    return 0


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


def atari(args) -> int:
    """Evaluator frames/s: (a) a batched evaluator actor acting in bfloat16, (a32) the same in float32,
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
    # each pair plays `steps` agent steps: one episode cut there, or more if the first ends sooner
    over = [*args.set, f"em.eval_steps={args.steps}", f"tasks.max_episode_steps={args.steps}"]
    cfg, task_set = load_config(path, [*over, "runtime.inference_dtype=bfloat16"])
    cfg32 = config_mod.load(path, [*over, "runtime.inference_dtype=float32"])
    if cfg.algorithm.kind != "iqn":
        raise UsageError(f"bench atari: needs algorithm.kind iqn, got {cfg.algorithm.kind}")
    skip, n_envs = cfg.tasks.frame_skip, envs_per_actor(cfg)
    games = list(range(min(n_envs, len(task_set.names))))
    state = make_algorithm(cfg.algorithm, task_set, seed=0).get_state()
    print(f"Atari benchmark: {len(games)} games ({', '.join(task_set.names[g] for g in games)}) played together, "
          f"{n_envs} environments per evaluator, {args.steps:,} agent steps ({skip} frames each) per game, "
          f"IQN K={cfg.algorithm.num_quantile_samples}, width {cfg.algorithm.width:g}, torch threads "
          f"{cfg.algorithm.torch_threads}, median of {args.repeats}")
    auto = precision.choose("auto", "cuda" if cfg.runtime.evaluator_gpus > 0 else "cpu")
    print(f"runtime.inference_dtype auto picks {auto.dtype} for these evaluators ({auto.why}); both are measured: "
          "(a) bfloat16, (a32) float32")
    rates: dict[str, list[float]] = {k: [] for k in ("a", "a32", "b", "c", "d")}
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

    def timed_eval(evaluate) -> float:
        start = time.perf_counter()
        results = evaluate()
        return sum(r.steps for r in results) * skip / (time.perf_counter() - start)

    rows = [k for k in (1, 2, 4, 8) if k <= len(task_set.names)]
    by_rows = {k: config_mod.load(path, [*over, f"runtime.envs_per_actor={k}"]) for k in rows}
    fresh_s: list[float] = []
    local_s: list[float] = []            # drawn in the replay's own process, one per update (replay.actor false)
    rows_rate: dict[int, list[float]] = {k: [] for k in rows}

    def stage(label: str, line: str) -> None:
        print(f"  {label}: {line}", flush=True)

    cluster.connect(cfg.runtime)
    try:
        probe = AtariProbe(cfg, cfg32, task_set, state, acting, by_rows)
        for repeat in range(args.repeats + 1):            # the first round warms up (envs built, code paths hot)
            label = "warm-up" if repeat == 0 else f"repeat {repeat}"
            got = {}
            for key, what, run in (("a", "(a) evaluator actor, bfloat16", lambda: probe.evaluate("bfloat16", repeat, games)),
                                   ("a32", "(a32) evaluator actor, float32", lambda: probe.evaluate("float32", repeat, games)),
                                   ("b", "(b) bfloat16 Evaluator in-process", lambda: local.evaluate(repeat, 0, state, games))):
                got[key] = timed_eval(run)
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
    print(f"(a32) batched evaluator actor, IQN acting in float32:  {med['a32']:8.0f} frames/s")
    print(f"(b)   the bfloat16 Evaluator in-process:               {med['b']:8.0f} frames/s")
    print(f"(c)   raw single-env ALE + preprocessing, random acts: {med['c']:8.0f} frames/s")
    print(f"(d)   collector actor -> frame replay actor:           {med['d']:8.0f} frames/s  (epsilon "
          f"{cfg.algorithm.epsilon_end:g}; d/c = {med['d'] / med['c']:.2f})")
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
    print(f"a/c = {med['a'] / med['c']:.2f}   a32/c = {med['a32'] / med['c']:.2f}   a/a32 = {med['a'] / med['a32']:.2f}"
          f"   a/b = {med['a'] / med['b']:.2f}   (target a/c >= 0.75)")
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
    updates: dict[str, float] = {}
    for device in devices:
        algo = make_algorithm(cfg.algorithm, task_set, seed=0, device=device)
        batches = [ring.sample(cfg.algorithm.batch_size, cfg.algorithm.n_step, cfg.algorithm.gamma, rng)
                   for _ in range(6)]
        algo.learn(batches[0], rng)
        start = time.perf_counter()
        for b in batches[1:]:
            algo.learn(b, rng)
        if device == "cuda":
            torch.cuda.synchronize()
        per_s = updates[device] = (len(batches) - 1) / (time.perf_counter() - start)
        print(f"IQN updates/s on {device}: {per_s:.2f} (batch {cfg.algorithm.batch_size}, "
              f"N = N' = {cfg.algorithm.num_tau_samples}/{cfg.algorithm.num_tau_prime_samples})")
    if args.rates:
        from emcluster_dist.costmodel import Rates
        from emcluster_dist.observe.files import write_json_atomic

        auto_rate = med["a"] if auto.dtype == "bfloat16" else med["a32"]
        write_json_atomic(Path(args.rates), asdict(Rates(str(path), auto_rate / skip, med["c"] / skip, med["d"] / skip,
                                                         updates["cpu"], batch_s, updates.get("cuda"),
                                                         {str(k): v / skip for k, v in rows_med.items()})))
        print(f"rates written to {args.rates} (emcluster bench plan CONFIG --rates {args.rates})")
    return 0


def plan(args) -> int:
    """The cost model (costmodel.py) of a config's iterations from the rates `bench atari --rates` wrote."""
    from emcluster_dist.costmodel import Layout, Rates, footprint, predict

    if args.nodes < 1:
        raise UsageError(f"bench plan: --nodes {args.nodes}: at least 1")
    if not args.rates:
        raise UsageError("bench plan: --rates FILE is needed (written by emcluster bench atari --rates FILE)")
    try:
        rates = Rates.load(args.rates)
    except (OSError, ValueError, TypeError) as e:
        raise UsageError(f"bench plan: --rates {args.rates}: {e}") from None
    cfg, task_set = load_config(args.config or "atari12", args.set)
    if cfg.em.eval_steps is None or cfg.algorithm.kind != "iqn":
        raise UsageError("bench plan: covers iqn configs with a step-budget E-step (em.eval_steps)")
    r = cfg.runtime
    cpus = args.cpus if args.cpus is not None else r.num_cpus
    if not cpus:
        raise UsageError("bench plan: --cpus N (the cluster's CPUs) is needed when runtime.num_cpus is not set")
    gpu = r.learner_gpus > 0
    if gpu and rates.cuda_updates_per_s is None and args.updates_per_s is None:
        raise UsageError("bench plan: the learners are on GPUs (runtime.learner_gpus) but the rates hold no CUDA "
                         "updates/s; give --updates-per-s")
    ups = args.updates_per_s or (rates.cuda_updates_per_s if gpu else rates.updates_per_s)
    n = policies_of(cfg.em, len(task_set.names))
    got = predict(cfg, rates, Layout.of(cfg, n, cpus, ups, args.episode_steps))
    print(f"cost model of {cfg.name}: {cfg.em.n_policies} policies, {cpus:g} CPUs, {r.evaluators} evaluators, "
          f"{r.collectors} collectors per policy, {ups:g} updates/s per learner; rates from {args.rates} "
          f"({rates.config}: evaluator {rates.eval_steps_per_s:.0f}, collector {rates.collect_steps_per_s:.0f} "
          f"agent steps/s)")
    print(f"E-step: {got.eval_steps:,} greedy steps, {got.e_step_s:.1f} s (bound by {got.e_bound}); M-steps: "
          f"{got.played:,} env steps per policy (episodes of {args.episode_steps or 'the cap'})")
    for i, (m, u, bound) in enumerate(zip(got.m_step_s, got.updates, got.m_bound)):
        if i < 3 or i == len(got.m_step_s) - 1:
            print(f"M-step of iteration {i}: {m:.1f} s, {u:,} updates (bound by {bound})")
    for schedule in ("sync", "overlap"):
        loop = got.loop_s(schedule)
        per = loop / len(got.m_step_s)
        last = got.iteration_s(len(got.m_step_s) - 1, schedule)
        print(f"predicted loop, em.schedule {schedule}: {loop:.1f} s for {len(got.m_step_s)} iterations ("
              + (f"{per / 3600:.2f} h" if per >= 3600 else f"{per:.1f} s") + f" per iteration; the last "
              f"{last:.1f} s)")
    fp = footprint(cfg, args.nodes, got)
    print(f"memory: each replay actor asks Ray for {fp.replay_bytes / 2**30:.1f} GiB; {n} policy groups (a learner "
          f"beside its replay) spread over {args.nodes} node{'s' if args.nodes > 1 else ''}: {fp.groups_per_node} "
          f"per node, {fp.memory_per_node / 2**30:.1f} GiB of replay per node (Ray puts more on a node only "
          "where its memory holds them)")
    apart = (f"; {fp.batch_bytes_apart / 1e9:.0f} GB if every replay were on another node than its learner"
             if args.nodes > 1 else "")
    print(f"replay batches: {fp.batch_bytes / 1e6:.2f} MB each, {fp.batches:,} in the last M-step: none across "
          f"nodes (each beside its learner){apart}")
    return 0


def _env_steps_per_s(env, steps: int, seed: int) -> float:
    """Env steps per second under uniform random actions, resets on episode ends included."""
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1.0, 1.0, (steps, *env.action_space.shape)).astype(np.float32)
    env.reset(seed=seed)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def envs(args) -> int:
    """Env steps/s of every custom BipedalWalker task against stock BipedalWalker-v3 (gym.make, as users
    make it), measured interleaved in one process, median of the repeats."""
    import gymnasium as gym

    from emcluster_dist.tasks import make_task_set

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    paths = [args.config] if args.config else ["bipedal_track", "bipedal_legs"]
    sets = [make_task_set(load_config(p, args.set)[0].tasks) for p in paths]
    if not all(ts.kind.startswith("bipedal") for ts in sets):
        raise UsageError("bench envs: needs a bipedal_track or bipedal_legs config")
    walkers = [(ts.names[t], ts.make_env(t, "train")) for ts in sets for t in range(len(ts.names))]
    stock = gym.make("BipedalWalker-v3")
    print(f"env benchmark: {args.steps:,} random-action steps per measurement (resets included), "
          f"median of {args.repeats}, interleaved with stock BipedalWalker-v3")
    rates: dict[str, list[float]] = {name: [] for name, _ in walkers}
    rates["stock"] = []
    for repeat in range(args.repeats):
        for name, env in [("stock", stock), *walkers]:
            rates[name].append(_env_steps_per_s(env, args.steps, seed=repeat))
    base = statistics.median(rates["stock"])
    print(f"{'stock BipedalWalker-v3':24s} {base:8.0f} steps/s")
    worst = min(statistics.median(rates[name]) for name, _ in walkers) / base
    for name, _ in walkers:
        med = statistics.median(rates[name])
        print(f"{name:24s} {med:8.0f} steps/s   ratio {med / base:.2f}")
    print(f"lowest ratio {worst:.2f}   (target >= 0.8)")
    return 0


def colocation(args) -> int:
    """Seconds per replay batch a learner fetches from a replay actor on its own node (as the placement
    plan puts them) against one on another node, on a two-node local cluster, same run."""
    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.frame_replay import batch_bytes
    from emcluster_dist.runtime.benchmarks import ColocationProbe, two_node_cluster
    from emcluster_dist.types import PolicyState

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    cfg, task_set = load_config(args.config or "atari_smoke", args.set)
    if cfg.algorithm.kind != "iqn":
        raise UsageError(f"bench colocation: needs algorithm.kind iqn (a frame replay), got {cfg.algorithm.kind}")
    a = cfg.algorithm
    acting = make_algorithm(a, task_set, seed=0).acting_state()
    acting = PolicyState(acting.arrays, {"env_steps": a.min_replay + a.epsilon_decay_steps, "updates": 0})
    only_game_0 = np.array([0] + [1] * (len(task_set.names) - 1))
    batch_mb = batch_bytes(a.batch_size, task_set.observation_space) / 1e6
    batches = 200
    print(f"colocation benchmark ({cfg.name}): a frame replay actor filled with {args.steps:,} steps of "
          f"{task_set.names[0]}, batches of {a.batch_size} ({batch_mb:.2f} MB, prefetch {cfg.replay.prefetch}) "
          f"fetched by a learner-side client on the replay's node and on another node of a two-node local "
          f"cluster, {batches} batches per repeat, median of {args.repeats}", flush=True)
    got: dict[str, list[float]] = {"co-located": [], "other node": []}
    with two_node_cluster() as (near, far):
        probe = ColocationProbe(cfg, task_set, near, far)
        try:
            nodes = probe.nodes()
            if nodes["co-located"] != near or nodes["other node"] != far:
                raise RunError(f"bench colocation: the fetchers are not where they were put: {nodes}")
            print(f"  replay filled: {probe.fill(only_game_0, acting, args.steps):,} rows", flush=True)
            for repeat in range(args.repeats + 1):          # the first round warms up
                line = []
                for where in got:                           # both in each round, side by side
                    s = probe.fetch(where, batches, seed=repeat)
                    line.append(f"{where} {s * 1e3:.2f} ms")
                    if repeat:
                        got[where].append(s)
                print(f"  {'warm-up' if repeat == 0 else f'repeat {repeat}'}: " + "  ".join(line) + " per batch",
                      flush=True)
        finally:
            probe.close()
    near_s, far_s = (statistics.median(got[w]) for w in ("co-located", "other node"))
    print(f"seconds per batch: co-located {near_s * 1e3:.2f} ms ({batch_mb / near_s / 1e3:.2f} GB/s), other node "
          f"{far_s * 1e3:.2f} ms ({batch_mb / far_s / 1e3:.2f} GB/s); other node / co-located {far_s / near_s:.2f}")
    return 0


def minatar(args) -> int:
    """MinAtar's costs and reference scores, in one process: per game, random play's mean return
    (uniform actions over the game's minimal set, the config's sticky actions and episode cap) and env
    steps/s; IQN updates/s at several quantile sample counts (N = N', batches of the config's size from a
    ring of random play) and acting's cost per batch of rows. What a MinAtar config's update period and
    quantile counts are chosen from (docs/results.md)."""
    import torch

    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.frame_replay import FrameRing

    if args.repeats < 1 or args.steps < 1:
        raise UsageError("--repeats and --steps: must be >= 1")
    cfg, task_set = load_config(args.config or "minatar", args.set)
    if cfg.tasks.kind != "minatar" or cfg.algorithm.kind != "iqn":
        raise UsageError("bench minatar: needs tasks.kind minatar and algorithm.kind iqn")
    a = cfg.algorithm
    torch.set_num_threads(a.torch_threads)
    rng = np.random.default_rng(0)
    episodes = args.repeats * 20
    print(f"MinAtar benchmark: {len(task_set.names)} games, random play {episodes} episodes per game "
          f"(sticky {cfg.tasks.sticky_actions:g}, cap {cfg.tasks.max_episode_steps:,}); IQN batch {a.batch_size}, "
          f"K={a.num_quantile_samples}, torch threads {a.torch_threads}")
    print(f"{'game':<16} {'random return':>14} {'+-':>6} {'episode steps':>13} {'env steps/s':>11}")
    ring = FrameRing(max(1000, args.steps), task_set.observation_space.shape[1:], 1)
    for t, name in enumerate(task_set.names):
        env = task_set.make_env(t, "eval")
        returns, steps, start = [], 0, time.perf_counter()
        for episode in range(episodes):
            obs, _ = env.reset(seed=int(rng.integers(2**31)))
            total, done = 0.0, False
            while not done:
                action = int(rng.integers(task_set.action_counts[t]))
                nxt, reward, term, trunc, _ = env.step(action)
                if t == 0 and len(ring) < ring.capacity:
                    ring.add(obs, action, reward, nxt, term, trunc)
                total, steps, obs, done = total + reward, steps + 1, nxt, term or trunc
            returns.append(total)
        rate = steps / (time.perf_counter() - start)
        print(f"{name:<16} {np.mean(returns):>14.3f} {np.std(returns) / np.sqrt(len(returns)):>6.3f} "
              f"{steps / episodes:>13.1f} {rate:>11,.0f}", flush=True)
    print(f"{'N = N_prime':<12} {'updates/s':>10} {'ms/update':>10}   (batch {a.batch_size}, a ring of {len(ring):,} "
          f"steps of {task_set.names[0]})")
    for n in (8, 16, 32, 64):
        c = config_mod.load(args.config or "minatar",
                            [*args.set, f"algorithm.num_tau_samples={n}", f"algorithm.num_tau_prime_samples={n}"])
        algo = make_algorithm(c.algorithm, task_set, seed=0)
        batches = [ring.sample(a.batch_size, a.n_step, a.gamma, rng) for _ in range(4 + 8 * args.repeats)]
        for b in batches[:4]:
            algo.learn(b, rng)
        start = time.perf_counter()
        for b in batches[4:]:
            algo.learn(b, rng)
        per = (time.perf_counter() - start) / (len(batches) - 4)
        print(f"{n:<12} {1 / per:>10.1f} {per * 1e3:>10.2f}", flush=True)
    algo = make_algorithm(a, task_set, seed=0)
    obs = np.stack([ring.sample(1, 1, 1.0, rng).obs[0] for _ in range(16)])
    for rows in (1, 16):
        start = time.perf_counter()
        for _ in range(50 * args.repeats):
            algo.act_batch(obs[:rows], np.zeros(rows, np.int64), False, rng)
        per = (time.perf_counter() - start) / (50 * args.repeats)
        print(f"acting, {rows:>2} rows per forward pass (K={a.num_quantile_samples}): {per * 1e3:.2f} ms "
              f"({rows / per:,.0f} steps/s)")
    return 0


def _sb3_walker(cfg, steps: int, every: int, episodes: int, out: Path, seed: int, stream) -> list[tuple[int, float]]:
    """Stable-Baselines3 TD3 with `cfg`'s settings (the RL Zoo's for BipedalWalker-v3) on the task's own
    environment, evaluated greedily on `episodes` episodes every `every` steps; checkpointed (model and
    replay buffer) at each evaluation into `out`, so a stopped run continues where it was."""
    import io as io_

    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.logger import configure as configure_sb3_logger
    from stable_baselines3.common.noise import NormalActionNoise

    from emcluster_dist.observe.files import write_bytes_atomic, write_json_atomic

    a, env_id = cfg.algorithm, cfg.tasks.envs[0]
    torch.set_num_threads(a.torch_threads)
    env, evaluation = gym.make(env_id), gym.make(env_id)
    half = float(env.action_space.high[0])
    n_act = env.action_space.shape[0]
    curve_path, model_path, buffer_path = out / "curve.json", out / "model.zip", out / "replay.pkl"
    curve: list[tuple[int, float]] = []
    if curve_path.exists() and model_path.exists() and buffer_path.exists():
        curve = [tuple(p) for p in json.loads(curve_path.read_text())]
        model = SB3TD3.load(model_path, env=env, device="cpu")
        model.load_replay_buffer(buffer_path)
        print(f"  sb3: continuing from {model.num_timesteps:,} steps", file=stream, flush=True)
    else:
        model = SB3TD3("MlpPolicy", env, learning_rate=a.lr, buffer_size=a.buffer_capacity, batch_size=a.batch_size,
                       learning_starts=a.warmup_steps, tau=a.tau, gamma=a.gamma, train_freq=1,
                       gradient_steps=max(1, round(a.update_rate)), policy_delay=a.policy_delay,
                       target_policy_noise=a.target_noise * half, target_noise_clip=a.noise_clip * half,
                       action_noise=NormalActionNoise(np.zeros(n_act), np.full(n_act, a.exploration_noise * half)),
                       policy_kwargs={"net_arch": list(a.hidden)}, seed=seed, device="cpu", verbose=0)
    # SB3 otherwise makes a new logger folder in the system's temp directory at every learn() call
    model.set_logger(configure_sb3_logger(str(out / "log"), []))
    rng = np.random.default_rng(seed)
    while model.num_timesteps < steps:
        start = time.perf_counter()
        model.learn(min(every, steps - model.num_timesteps), reset_num_timesteps=False)
        returns = []
        for _ in range(episodes):
            obs, _ = evaluation.reset(seed=int(rng.integers(2**31)))
            total, done = 0.0, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, term, trunc, _ = evaluation.step(action)
                total, done = total + float(reward), term or trunc
            returns.append(total)
        curve.append((int(model.num_timesteps), float(np.mean(returns))))
        for path, save in ((model_path, model.save), (buffer_path, model.save_replay_buffer)):
            buf = io_.BytesIO()
            save(buf)
            write_bytes_atomic(path, buf.getvalue())
        write_json_atomic(curve_path, curve)
        print(f"  sb3: {curve[-1][0]:>9,} steps  mean return {curve[-1][1]:9.2f}  "
              f"({time.perf_counter() - start:.0f} s)", file=stream, flush=True)
    return curve


def walker(args) -> int:
    """This system's TD3 (learner and replay actors on Ray, `emcluster train`) and Stable-Baselines3's TD3
    with the same settings on the same environment, started together, each for --steps env steps and
    evaluated every T_M steps on em.eval_episodes greedy episodes; both curves on one picture. A run that
    stopped continues where it was (both sides checkpoint at each evaluation)."""
    import subprocess
    import sys

    from emcluster_dist.observe import plots
    from emcluster_dist.observe.files import append_log

    cfg, task_set = load_config(args.config or "walker_stock", args.set)
    if cfg.tasks.kind != "gym" or cfg.algorithm.kind != "td3" or len(task_set.names) != 1:
        raise UsageError("bench walker: needs a single-task tasks.kind gym config with algorithm.kind td3")
    if args.steps < cfg.em.steps_per_m_step:
        raise UsageError(f"--steps: at least em.steps_per_m_step ({cfg.em.steps_per_m_step:,})")
    iterations = args.steps // cfg.em.steps_per_m_step
    out = Path(args.out) if args.out else Path("runs") / f"bench-walker-{time.strftime('%Y%m%d-%H%M%S')}"
    ours_dir, sb3_dir = out / "emcluster", out / "sb3"
    command = [sys.executable, "-m", "emcluster_dist", "train", args.config or "walker_stock", *[
        x for item in args.set for x in ("--set", item)], "--set", f"em.iterations={iterations}",
        "--set", "observe.progress_interval_s=60", "--run-dir", str(ours_dir)]
    if (ours_dir / "summary.json").exists():
        command = None
    elif (ours_dir / "config.yaml").exists():
        command.append("--resume")
    print(f"walker benchmark: {task_set.names[0]}, TD3 {cfg.algorithm.hidden}, {iterations * cfg.em.steps_per_m_step:,} "
          f"env steps each, evaluated every {cfg.em.steps_per_m_step:,} on {cfg.em.eval_episodes} greedy episodes; "
          f"this system's run in {ours_dir}, Stable-Baselines3's in {sb3_dir}", flush=True)
    log = append_log(out / "emcluster.log") if command else None
    child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT) if command else None
    try:
        sb3 = _sb3_walker(cfg, iterations * cfg.em.steps_per_m_step, cfg.em.steps_per_m_step, cfg.em.eval_episodes,
                          sb3_dir, cfg.seed, sys.stdout)
        if child is not None and child.wait() != 0:
            raise UsageError(f"bench walker: this system's run failed (exit {child.returncode}); see {out / 'emcluster.log'}")
    finally:
        if child is not None and child.poll() is None:
            child.terminate()
        if log is not None:
            log.close()
    import pyarrow.parquet as pq

    table = pq.read_table(ours_dir / "metrics" / "returns.parquet").to_pydict()
    ours = list(zip(table["env_steps"], table["return"]))[1:]        # after each M-step (E-step 0: untrained)
    ours = [(int(s), float(r)) for s, r in ours]
    held = json.loads((ours_dir / "summary.json").read_text())
    # an M-step ends with a whole episode, so this system's E-steps fall a little past SB3's round
    # counts: each row is one evaluation of each, at its own env steps
    print(f"{'emcluster_dist':>26} {'stable-baselines3':>26}\n{'env steps':>12} {'return':>13} {'env steps':>12} {'return':>13}")
    for (s_ours, r_ours), (s_sb3, r_sb3) in zip(ours, sb3):
        print(f"{s_ours:>12,} {r_ours:>13.2f} {s_sb3:>12,} {r_sb3:>13.2f}")
    budget = sb3[-1][0]
    at = next(((s, r) for s, r in ours if s >= budget), ours[-1])     # the first E-step at or past the budget
    print(f"at the budget: emcluster_dist {at[1]:.2f} at {at[0]:,} steps against Stable-Baselines3 {sb3[-1][1]:.2f} at "
          f"{budget:,}; this system's last E-step {ours[-1][1]:.2f} at {ours[-1][0]:,} steps (held out on fresh start "
          f"states {held['held_out_mean']:.2f}); wall time {held['wall_time_s']:.0f} s (this system's run)")
    path = plots.compare_curves({"emcluster_dist TD3 (Ray actors)": ([s for s, _ in ours], [r for _, r in ours]),
                                 "Stable-Baselines3 TD3": ([s for s, _ in sb3], [r for _, r in sb3])},
                                out / "walker.png", f"TD3 on {task_set.names[0]}, RL Zoo settings, seed {cfg.seed}")
    print(f"picture: {path}")
    return 0
