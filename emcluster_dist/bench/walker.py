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


def _sb3_walker(cfg, steps: int, every: int, episodes: int, out: Path, seed: int, stream) -> list[tuple[int, float]]:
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
    curve_path, model_path, buffer_path, made_path = (out / n for n in ("curve.json", "model.zip", "replay.pkl",
                                                                        "made.json"))
    made = json.loads(made_path.read_text()) if made_path.exists() else {"seed": seed, "continued_at": []}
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
        curve, made, model = [], {"seed": seed, "continued_at": []}, sb3_td3(a, env, seed)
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
        for path, save in ((model_path, model.save), (buffer_path, model.save_replay_buffer)):
            buf = io_.BytesIO()
            save(buf)
            write_bytes_atomic(path, buf.getvalue())
        write_json_atomic(made_path, made)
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


def _restore_sides(records: Path, ours_dir: Path, sb3_dir: Path) -> list[str]:
    """The sides kept finished in `records` (emcluster/: the run's record; sb3/: its curve and how it was
    made) copied where the comparison reads them, unless that side is there as far; the sides restored."""
    from emcluster_dist.observe import records as records_mod
    from emcluster_dist.observe.files import write_bytes_atomic

    restored = []
    if (records / "emcluster" / "summary.json").is_file() and not (ours_dir / "summary.json").is_file():
        records_mod.keep(records / "emcluster", ours_dir)
        restored.append("emcluster")
    kept = _finished(records / "sb3" / "curve.json")
    if kept and _finished(sb3_dir / "curve.json") < kept:
        for name in ("made.json", "curve.json"):         # the curve last: it says how far the side is
            write_bytes_atomic(sb3_dir / name, (records / "sb3" / name).read_bytes())
        restored.append("sb3")
    return restored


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
            _sb3_walker(cfg, steps, cfg.em.steps_per_m_step, cfg.em.eval_episodes, sb3_dir, cfg.seed, sys.stdout)
            if records is not None:
                for name in ("made.json", "curve.json"):     # the curve last: it says the side is finished
                    write_bytes_atomic(records / "sb3" / name, (sb3_dir / name).read_bytes())
        if child is not None and child.wait() != 0:
            raise UsageError(f"bench walker: this system's run failed (exit {child.returncode}); see {out / 'emcluster.log'}")
    finally:
        if child is not None and child.poll() is None:
            child.terminate()
        if log is not None:
            log.close()
    if records is not None and (ours_dir / "summary.json").is_file():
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
    path = plots.compare_curves({"emcluster_dist TD3 (Ray actors)": ([s for s, _ in ours], [r for _, r in ours]),
                                 "Stable-Baselines3 TD3": ([s for s, _ in sb3], [r for _, r in sb3])},
                                out / "walker.png", f"TD3 on {task_set.names[0]}, RL Zoo settings, seed {cfg.seed}")
    print(f"picture: {path}")
    return 0
