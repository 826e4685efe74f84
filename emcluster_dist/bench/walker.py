"""`emcluster bench walker`: this system's TD3 (learner and replay actors on Ray) and Stable-Baselines3's
with the same settings on the same environment, started together, both curves on one picture."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from emcluster_dist.observe.progress import duration
from emcluster_dist.runner import load_config
from emcluster_dist.types import UsageError


def sb3_td3(a, env, seed: int):
    """Stable-Baselines3's TD3 with the settings of this system's TD3 config `a` on `env`. Both add their
    exploration and target noise to actions scaled to [-1, 1] (SB3: scale_action before the noise, the
    actor's tanh output for the target), so the noise settings pass as they are, whatever the action
    bounds (multiplying them by the bound gave twice the noise on the pendulum's [-2, 2])."""
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.noise import NormalActionNoise

    n_act = env.action_space.shape[0]
    return SB3TD3("MlpPolicy", env, learning_rate=a.lr, buffer_size=a.buffer_capacity, batch_size=a.batch_size,
                  learning_starts=a.warmup_steps, tau=a.tau, gamma=a.gamma, train_freq=1,
                  gradient_steps=max(1, round(a.update_rate)), policy_delay=a.policy_delay,
                  target_policy_noise=a.target_noise, target_noise_clip=a.noise_clip,
                  action_noise=NormalActionNoise(np.zeros(n_act), np.full(n_act, a.exploration_noise)),
                  policy_kwargs={"net_arch": list(a.hidden)}, seed=seed, device="cpu", verbose=0)


# Both sides are scored on the same fixed start states (--paired-starts, 50 by default) at a third, two
# thirds and all of the budget (100k, 200k and 300k of 300k steps), greedy in float32, beside their
# curves' few greedy episodes per evaluation: 50 episodes give each side's mean an interval the
# 5-episode curve points cannot, and the same start states pair the two sides episode by episode.
def paired_points(steps: int, every: int) -> list[int]:
    """The env steps (multiples of the evaluation period `every`) at which both sides are scored."""
    return sorted({max(every, round(steps * k / 3 / every) * every) for k in (1, 2, 3)})


def paired_seeds(seed: int, n: int) -> list[int]:
    """The reset seeds of the `n` start states both sides are scored on: drawn from the run's seed alone,
    apart from every stream either side trains or evaluates with."""
    return [int(s) for s in np.random.default_rng([seed, 0x9A1E]).integers(2**31, size=n)]


def play_starts(act, env_id: str, seeds: list[int]) -> list[float]:
    """The return of one episode of `act` (observation -> action, greedy) from each reset seed."""
    import gymnasium as gym

    env, returns = gym.make(env_id), []
    try:
        for s in seeds:
            obs, _ = env.reset(seed=s)
            total, done = 0.0, False
            while not done:
                obs, reward, term, trunc, _ = env.step(act(obs))
                total, done = total + float(reward), term or trunc
            returns.append(total)
    finally:
        env.close()
    return returns


def _paired_of(path: Path) -> dict:
    """A side's paired scores kept in `path` (paired.json), or {} where none are kept yet."""
    return json.loads(path.read_text()) if path.is_file() else {}


def _paired_due(paired: dict, at_steps: int, steps: int, every: int) -> list[int]:
    """The paired points of a run of `steps` reached by `at_steps` and not yet scored."""
    return [p for p in paired_points(steps, every) if p <= at_steps and str(p) not in paired]


def _paired_ours(run_dir: Path, cfg, task_set, steps: int, starts: int) -> dict[str, dict]:
    """This system's side scored at each paired point: the policy of the first checkpoint at or past it
    (an M-step ends with a whole episode, so a little past), greedy in float32 on paired_seeds; kept in
    run_dir/paired.json (written once: the checkpoints do not change after the run has finished)."""
    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.observe.checkpoints import CheckpointStore
    from emcluster_dist.observe.files import write_json_atomic

    path = run_dir / "paired.json"
    paired = _paired_of(path)
    due = _paired_due(paired, steps, steps, cfg.em.steps_per_m_step)
    if not due:
        return paired
    store = CheckpointStore(run_dir / "checkpoints")
    loops = [(p, store.load(p)) for p in store.list()]
    seeds = paired_seeds(cfg.seed, starts)
    rng = np.random.default_rng(0)                  # greedy acting draws nothing from it
    for point in due:
        found = next(((p, c) for p, c in loops if c.loop.env_steps >= point), None)
        if found is None:
            raise UsageError(f"bench walker: {run_dir / 'checkpoints'} has no checkpoint at or past {point:,} env "
                             "steps to score (observe.keep_checkpoints must keep them all: 0)")
        algo = make_algorithm(cfg.algorithm, task_set, seed=cfg.seed, inference_dtype="float32")
        algo.set_state(found[1].states[0])
        returns = play_starts(lambda obs: algo.act(obs, 0, False, rng), cfg.tasks.envs[0], seeds)
        paired[str(point)] = {"env_steps": found[1].loop.env_steps, "returns": returns}
        print(f"  emcluster: scored at {found[1].loop.env_steps:,} steps on {len(seeds)} fixed start states: "
              f"mean {np.mean(returns):.2f}", flush=True)
    write_json_atomic(path, paired)
    return paired


def _sb3_walker(cfg, steps: int, every: int, episodes: int, out: Path, seed: int, stream,
                starts: int = 50) -> list[tuple[int, float]]:
    """Stable-Baselines3 TD3 with `cfg`'s settings (the RL Zoo's for BipedalWalker-v3) on the task's own
    environment, evaluated greedily on `episodes` episodes every `every` steps; checkpointed (model and
    replay buffer) at each evaluation into `out`, so a stopped run continues where it was. out/made.json
    says how the curve was made: the steps at which it was continued (SB3 reloads its model and its
    whole buffer, not its random streams: a continued curve is not the uninterrupted one to the digit)."""
    import io as io_

    import gymnasium as gym
    import torch
    from stable_baselines3 import TD3 as SB3TD3
    from stable_baselines3.common.logger import configure as configure_sb3_logger

    from emcluster_dist.observe.files import write_bytes_atomic, write_json_atomic

    a, env_id = cfg.algorithm, cfg.tasks.envs[0]
    curve_path, model_path, buffer_path, made_path, paired_path = (
        out / n for n in ("curve.json", "model.zip", "replay.pkl", "made.json", "paired.json"))
    made = json.loads(made_path.read_text()) if made_path.exists() else {"seed": seed, "continued_at": []}
    paired = _paired_of(paired_path)
    curve: list[tuple[int, float]] = []
    if curve_path.exists():
        curve = [tuple(p) for p in json.loads(curve_path.read_text())]
        if curve and curve[-1][0] >= steps:            # finished (perhaps restored from a record): nothing to train
            print(f"  sb3: finished at {curve[-1][0]:,} steps", file=stream, flush=True)
            return curve
    torch.set_num_threads(a.torch_threads)
    env, evaluation = gym.make(env_id), gym.make(env_id)
    if curve and model_path.exists() and buffer_path.exists():
        model = SB3TD3.load(model_path, env=env, device="cpu")
        model.load_replay_buffer(buffer_path)
        made["continued_at"].append(int(model.num_timesteps))
        print(f"  sb3: continuing from {model.num_timesteps:,} steps", file=stream, flush=True)
    else:
        curve, made, paired, model = [], {"seed": seed, "continued_at": []}, {}, sb3_td3(a, env, seed)
    # SB3 otherwise makes a new logger folder in the system's temp directory at every learn() call
    model.set_logger(configure_sb3_logger(str(out / "log"), []))
    while model.num_timesteps < steps:
        start = time.perf_counter()
        model.learn(min(every, steps - model.num_timesteps), reset_num_timesteps=False)
        returns = []
        # each evaluation's start states from the seed and its index: the same whether the run was continued or not
        rng = np.random.default_rng([seed, len(curve)])
        for _ in range(episodes):
            obs, _ = evaluation.reset(seed=int(rng.integers(2**31)))
            total, done = 0.0, False
            while not done:
                action, _ = model.predict(obs, deterministic=True)
                obs, reward, term, trunc, _ = evaluation.step(action)
                total, done = total + float(reward), term or trunc
            returns.append(total)
        curve.append((int(model.num_timesteps), float(np.mean(returns))))
        for point in _paired_due(paired, model.num_timesteps, steps, every):     # float32: SB3's own precision
            scored = play_starts(lambda o: model.predict(o, deterministic=True)[0], env_id, paired_seeds(seed, starts))
            paired[str(point)] = {"env_steps": int(model.num_timesteps), "returns": scored}
            print(f"  sb3: scored at {model.num_timesteps:,} steps on {len(scored)} fixed start states: mean "
                  f"{np.mean(scored):.2f}", file=stream, flush=True)
        for path, save in ((model_path, model.save), (buffer_path, model.save_replay_buffer)):
            buf = io_.BytesIO()
            save(buf)
            write_bytes_atomic(path, buf.getvalue())
        write_json_atomic(made_path, made)
        write_json_atomic(paired_path, paired)
        write_json_atomic(curve_path, curve)
        took = time.perf_counter() - start
        left = -(-(steps - model.num_timesteps) // every)             # evaluations still to come
        print(f"  sb3: {curve[-1][0]:>9,} steps  mean return {curve[-1][1]:9.2f}  ({took:.0f} s"
              + (f", ETA {duration(left * took)})" if left else ")"), file=stream, flush=True)
    return curve


def _finished(curve_path: Path) -> int:
    """The env steps of the SB3 curve at `curve_path` (0: none)."""
    curve = json.loads(curve_path.read_text()) if curve_path.is_file() else []
    return int(curve[-1][0]) if curve else 0


SB3_RECORD = ("made.json", "paired.json", "curve.json")      # the curve last: it says how far the side is


def _restore_sides(records: Path, ours_dir: Path, sb3_dir: Path) -> list[str]:
    """The sides kept finished in `records` (emcluster/: the run's record; sb3/: its curve and how it was
    made) copied where the comparison reads them, unless that side is there as far; the sides restored."""
    from emcluster_dist.observe import records as records_mod
    from emcluster_dist.observe.files import write_bytes_atomic

    restored = []
    if (records / "emcluster" / "summary.json").is_file() and not (ours_dir / "summary.json").is_file():
        if (records / "emcluster" / "paired.json").is_file():
            write_bytes_atomic(ours_dir / "paired.json", (records / "emcluster" / "paired.json").read_bytes())
        records_mod.keep(records / "emcluster", ours_dir)
        restored.append("emcluster")
    kept = _finished(records / "sb3" / "curve.json")
    if kept and _finished(sb3_dir / "curve.json") < kept:
        for name in SB3_RECORD:                          # the curve last: it says how far the side is
            if (records / "sb3" / name).is_file():
                write_bytes_atomic(sb3_dir / name, (records / "sb3" / name).read_bytes())
        restored.append("sb3")
    return restored


def _paired_table(ours: dict, sb3: dict) -> list[str]:
    """Lines comparing the two sides at each paired point both have: each side's mean with its 95%
    interval over the fixed start states, and the paired difference (this system minus SB3) with its."""
    from emcluster_dist.observe.aggregate import mean_ci95

    lines = [f"{'paired':>8} {'env steps':>9} {'emcluster_dist (95% CI)':>24} {'env steps':>9} "
             f"{'stable-baselines3 (95% CI)':>27} {'difference (95% CI)':>22}"]
    for point in sorted({int(p) for p in ours} & {int(p) for p in sb3}):
        if len(ours[str(point)]["returns"]) != len(sb3[str(point)]["returns"]):
            continue
        a, b = (np.asarray(side[str(point)]["returns"], dtype=float) for side in (ours, sb3))
        cells = ["{:8.2f} +- {:6.2f}".format(*mean_ci95(x)) for x in (a, b, a - b)]     # paired: the differences' t
        lines.append(f"{point:>8,} {ours[str(point)]['env_steps']:>9,} {cells[0]:>24} "
                     f"{sb3[str(point)]['env_steps']:>9,} {cells[1]:>27} {cells[2]:>22}")
    return lines


def walker(args) -> int:
    """This system's TD3 (learner and replay actors on Ray, `emcluster train`) and Stable-Baselines3's TD3
    with the same settings on the same environment, started together (or one side at a time: --side),
    each for --steps env steps and evaluated every T_M steps on em.eval_episodes greedy episodes; both
    curves on one picture once both sides are finished. A run that stopped continues where it was (both
    sides checkpoint at each evaluation). With --records DIR, each side's record is kept in DIR as it
    finishes and restored from there first, so a comparison can span machines whose runs/ is gone."""
    import subprocess
    import sys

    from emcluster_dist.observe import plots
    from emcluster_dist.observe import records as records_mod
    from emcluster_dist.observe.files import append_log, write_bytes_atomic

    cfg, task_set = load_config(args.config or "walker_stock", args.set)
    if cfg.tasks.kind != "gym" or cfg.algorithm.kind != "td3" or len(task_set.names) != 1:
        raise UsageError("bench walker: needs a single-task tasks.kind gym config with algorithm.kind td3")
    if args.paired_starts < 2:
        raise UsageError(f"--paired-starts: at least 2 (an interval needs two), got {args.paired_starts}")
    if args.steps < cfg.em.steps_per_m_step:
        raise UsageError(f"--steps: at least em.steps_per_m_step ({cfg.em.steps_per_m_step:,})")
    iterations = args.steps // cfg.em.steps_per_m_step
    steps = iterations * cfg.em.steps_per_m_step
    out = Path(args.out) if args.out else Path("runs") / f"bench-walker-{time.strftime('%Y%m%d-%H%M%S')}"
    ours_dir, sb3_dir = out / "emcluster", out / "sb3"
    records = Path(args.records) if args.records else None
    if records is not None:
        restored = _restore_sides(records, ours_dir, sb3_dir)
        if restored:
            print(f"walker benchmark: restored the finished {' and '.join(restored)} side from {records}", flush=True)
    sides = ("emcluster", "sb3") if args.side == "both" else (args.side,)
    command = [sys.executable, "-m", "emcluster_dist", "train", args.config or "walker_stock", *[
        x for item in args.set for x in ("--set", item)], "--set", f"em.iterations={iterations}",
        "--set", "observe.progress_interval_s=60", "--run-dir", str(ours_dir)]
    if (ours_dir / "summary.json").exists() or "emcluster" not in sides:
        command = None
    elif (ours_dir / "config.yaml").exists():
        command.append("--resume")
    print(f"walker benchmark: {task_set.names[0]}, TD3 {cfg.algorithm.hidden}, {steps:,} "
          f"env steps each, evaluated every {cfg.em.steps_per_m_step:,} on {cfg.em.eval_episodes} greedy episodes; "
          f"this system's run in {ours_dir}, Stable-Baselines3's in {sb3_dir}", flush=True)
    log = append_log(out / "emcluster.log") if command else None
    child = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT) if command else None
    try:
        if "sb3" in sides:
            _sb3_walker(cfg, steps, cfg.em.steps_per_m_step, cfg.em.eval_episodes, sb3_dir, cfg.seed, sys.stdout,
                        args.paired_starts)
            if records is not None:
                for name in SB3_RECORD:                      # the curve last: it says the side is finished
                    write_bytes_atomic(records / "sb3" / name, (sb3_dir / name).read_bytes())
        if child is not None and child.wait() != 0:
            raise UsageError(f"bench walker: this system's run failed (exit {child.returncode}); see {out / 'emcluster.log'}")
    finally:
        if child is not None and child.poll() is None:
            child.terminate()
        if log is not None:
            log.close()
    ours_paired = {}
    if (ours_dir / "summary.json").is_file():
        if (ours_dir / "checkpoints").is_dir():
            ours_paired = _paired_ours(ours_dir, cfg, task_set, steps, args.paired_starts)
        elif (ours_dir / "paired.json").is_file():
            ours_paired = _paired_of(ours_dir / "paired.json")
        else:
            print("walker benchmark: this system's side has no checkpoints to score on the fixed start states "
                  "(its record was kept before they were scored)", flush=True)
        if records is not None:
            if ours_paired:
                write_bytes_atomic(records / "emcluster" / "paired.json", (ours_dir / "paired.json").read_bytes())
            records_mod.keep(ours_dir, records / "emcluster")
    missing = [side for side, done in (("emcluster", (ours_dir / "summary.json").is_file()),
                                       ("sb3", _finished(sb3_dir / "curve.json") >= steps)) if not done]
    if missing:
        print(f"walker benchmark: the {' and '.join(missing)} side is not finished yet (--side "
              f"{missing[0] if len(missing) == 1 else 'both'} runs it); the comparison waits for both", flush=True)
        return 0
    sb3 = [tuple(p) for p in json.loads((sb3_dir / "curve.json").read_text())]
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
    made = json.loads((sb3_dir / "made.json").read_text()) if (sb3_dir / "made.json").is_file() else {}
    resumes = held.get("resumes", [])
    ours_made = ("uninterrupted" if not resumes else f"resumed {len(resumes)} time(s), "
                 f"{'exactly' if held.get('exact') else 'NOT exactly'} (at iterations "
                 f"{', '.join(str(r['iteration']) for r in resumes)})")
    theirs = made.get("continued_at", [])
    sb3_made = ("uninterrupted" if not theirs else f"continued at {', '.join(f'{n:,}' for n in theirs)} steps "
                "(model and whole buffer reloaded, random streams not)")
    print(f"how each was made: emcluster_dist {ours_made}; Stable-Baselines3 {sb3_made}")
    sb3_paired = _paired_of(sb3_dir / "paired.json")
    if ours_paired and sb3_paired:
        print(f"both sides on the same {args.paired_starts} fixed start states, greedy, float32:")
        print("\n".join(_paired_table(ours_paired, sb3_paired)))
    path = plots.compare_curves({"emcluster_dist TD3 (Ray actors)": ([s for s, _ in ours], [r for _, r in ours]),
                                 "Stable-Baselines3 TD3": ([s for s, _ in sb3], [r for _, r in sb3])},
                                out / "walker.png", f"TD3 on {task_set.names[0]}, RL Zoo settings, seed {cfg.seed}")
    print(f"picture: {path}")
    return 0


def _side_curves(seed_dir: Path) -> tuple[list[tuple[int, float]], list[tuple[int, float]], dict, dict]:
    """One seed's kept comparison (`bench walker --records seed_dir`): this system's E-step curve (after
    each M-step), SB3's, and each side's paired scores ({} where not kept)."""
    import pyarrow.parquet as pq

    table = pq.read_table(seed_dir / "emcluster" / "metrics" / "returns.parquet").to_pydict()
    ours = [(int(s), float(r)) for s, r in zip(table["env_steps"], table["return"])][1:]
    sb3 = [(int(s), float(r)) for s, r in json.loads((seed_dir / "sb3" / "curve.json").read_text())]
    paired = [_paired_of(seed_dir / side / "paired.json") for side in ("emcluster", "sb3")]
    return ours, sb3, paired[0], paired[1]


def join(args) -> int:
    """`emcluster analyse walker SEED_DIR...`: the seeds' comparisons joined (each SEED_DIR a `bench walker
    --records` directory with both sides finished): at each paired point, each side's mean over the
    seeds' fixed-start-state means with its 95% interval over seeds, and the paired difference's; both
    mean curves with 95% bands over seeds on one picture (--out DIR/walker.png)."""
    from emcluster_dist.observe import plots
    from emcluster_dist.observe.aggregate import mean_ci95

    dirs = [Path(p) for p in args.runs]
    for d in dirs:
        for need in ("emcluster/summary.json", "sb3/curve.json"):
            if not (d / need).is_file():
                raise UsageError(f"{d}: not a finished walker comparison (no {need}; `emcluster bench walker "
                                 f"--records {d}` keeps both sides there)")
    seeds = {d: _side_curves(d) for d in dirs}
    print(f"walker comparison over {len(dirs)} seeds ({', '.join(d.name for d in dirs)}); each seed's side scored "
          "on the same fixed start states, greedy, float32")
    points = sorted(set.intersection(*[{int(p) for p in o} & {int(p) for p in t} for _, _, o, t in seeds.values()]))
    print(f"{'env steps':>10} {'emcluster_dist (95% CI)':>24} {'stable-baselines3 (95% CI)':>27} "
          f"{'difference (95% CI)':>22} {'episodes a side':>16}")
    for point in points:
        ours = [np.mean(o[str(point)]["returns"]) for _, _, o, _ in seeds.values()]
        theirs = [np.mean(t[str(point)]["returns"]) for _, _, _, t in seeds.values()]
        cells = ["{:8.2f} +- {:6.2f}".format(*mean_ci95(x)) for x in (ours, theirs, np.subtract(ours, theirs))]
        episodes = sum(len(o[str(point)]["returns"]) for _, _, o, _ in seeds.values())
        print(f"{point:>10,} {cells[0]:>24} {cells[1]:>27} {cells[2]:>22} {episodes:>16,}")
    if not points:
        print("(no paired point kept by every seed's two sides)")
    rows = min(min(len(o), len(t)) for o, t, _, _ in seeds.values())
    bands = {}
    for name, k in (("emcluster_dist TD3 (Ray actors)", 0), ("Stable-Baselines3 TD3", 1)):
        stats = [mean_ci95([seeds[d][k][i][1] for d in dirs]) for i in range(rows)]
        steps = [seeds[dirs[0]][1][i][0] for i in range(rows)]         # SB3's round counts: evaluation i of each
        bands[name] = (steps, [m for m, _ in stats], [h for _, h in stats])
    out = Path(args.out or ".")
    path = plots.compare_bands(bands, out / "walker.png",
                               f"TD3 on BipedalWalker-v3, RL Zoo settings, {len(dirs)} seeds (95% bands)")
    print(f"picture: {path}")
    return 0
