"""`bench walker`'s Stable-Baselines3 side (bench/walker.sb3_td3): the same noise as this system's TD3,
whatever the action bounds."""

import numpy as np

from emcluster_dist import config as C

from conftest import CONFIGS


def test_sb3s_noise_is_this_systems_on_a_minus_2_to_2_action_space():
    """On the pendulum's [-2, 2] both add their noise in actions scaled to [-1, 1]: the exploration
    noise's spread, in env units, is sigma times the half-range for both, not twice it for SB3."""
    import gymnasium as gym

    from emcluster_dist.algorithms import make_algorithm
    from emcluster_dist.bench.walker import sb3_td3
    from emcluster_dist.tasks import make_task_set

    cfg = C.load(CONFIGS / "pendulum.yaml", ["algorithm.exploration_noise=0.1", "algorithm.warmup_steps=0"])
    a = cfg.algorithm
    env = gym.make("Pendulum-v1")
    assert float(env.action_space.high[0]) == 2.0
    model = sb3_td3(a, env, seed=0)
    assert model.target_policy_noise == a.target_noise and model.target_noise_clip == a.noise_clip
    # SB3's exploring action around its deterministic one at a fixed observation, many draws
    obs, _ = env.reset(seed=0)
    model._last_obs = obs[None]
    greedy, _ = model.predict(obs[None], deterministic=True)
    with_noise = np.array([model._sample_action(0, model.action_noise, 1)[0][0, 0] for _ in range(4000)])
    ours_algo = make_algorithm(a, make_task_set(cfg.tasks), seed=0)
    ours_greedy = ours_algo.act_batch(obs[None], np.array([0]), False, np.random.default_rng(0))[0, 0]
    rng = np.random.default_rng(1)
    ours = np.array([ours_algo.act_batch(obs[None], np.array([0]), True, rng)[0, 0] for _ in range(4000)])
    # where neither is near a bound (no clipping), the spread is sigma x 2 (the half-range) on both sides
    if abs(greedy[0, 0]) < 1.0 and abs(ours_greedy) < 1.0:
        np.testing.assert_allclose(np.std(with_noise - greedy[0, 0]), 0.2, rtol=0.08)
        np.testing.assert_allclose(np.std(ours - ours_greedy), 0.2, rtol=0.08)
    else:
        raise AssertionError(f"untrained actions at a bound ({greedy[0, 0]}, {ours_greedy}): pick another observation")


def test_both_walker_sides_are_scored_on_the_same_start_states_at_a_third_two_thirds_and_the_budget():
    """The paired points are 100k, 200k and 300k of a 300k budget (multiples of the evaluation period);
    the start states come from the seed alone, fewer of them are a prefix of more, and one policy
    played from them twice scores the same (a reset seed fixes the walker's terrain and start)."""
    from emcluster_dist.bench.walker import paired_points, paired_seeds, play_starts

    assert paired_points(300_000, 10_000) == [100_000, 200_000, 300_000]
    assert paired_points(1000, 1000) == [1000] and paired_points(3000, 1000) == [1000, 2000, 3000]
    assert paired_seeds(0, 50)[:2] == paired_seeds(0, 2) and paired_seeds(0, 2) != paired_seeds(1, 2)
    still = lambda obs: np.zeros(1, dtype=np.float32)          # noqa: E731
    first = play_starts(still, "Pendulum-v1", paired_seeds(0, 3))
    assert first == play_starts(still, "Pendulum-v1", paired_seeds(0, 3)) and len(set(first)) == 3


def test_analyse_walker_joins_the_seeds_paired_scores_and_draws_both_curves_with_bands(tmp_path, capsys):
    """Two seeds' kept comparisons: the paired row is the mean over seeds of each side's mean over its
    start states, and the difference's mean; a seed without its SB3 side is refused in one line."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from emcluster_dist import cli

    for seed, (ours, theirs) in enumerate([((10.0, 20.0), (0.0, 10.0)), ((30.0, 50.0), (20.0, 20.0))]):
        d = tmp_path / f"seed{seed}"
        (d / "emcluster" / "metrics").mkdir(parents=True)
        (d / "sb3").mkdir()
        (d / "emcluster" / "summary.json").write_text("{}")
        pq.write_table(pa.table({"env_steps": [0, 1005, 2010], "return": [-100.0, 1.0 + seed, 2.0 + seed]}),
                       d / "emcluster" / "metrics" / "returns.parquet")
        (d / "sb3" / "curve.json").write_text(json.dumps([[1000, 0.5], [2000, 1.5 + seed]]))
        for side, returns in (("emcluster", ours), ("sb3", theirs)):
            (d / side / "paired.json").write_text(json.dumps({"2000": {"env_steps": 2000, "returns": list(returns)}}))
    assert cli.main(["analyse", "walker", str(tmp_path / "seed0"), str(tmp_path / "seed1"), "--out",
                     str(tmp_path / "fig")]) == 0
    out = capsys.readouterr().out
    (row,) = [line for line in out.splitlines() if line.lstrip().startswith("2,000")]
    # seeds' means: this system 15 and 40 (27.5), SB3 5 and 20 (12.5), differences 10 and 20 (15)
    assert row.split()[1] == "27.50" and row.split()[4] == "12.50" and row.split()[7] == "15.00"
    assert row.split()[-1] == "4" and (tmp_path / "fig" / "walker.png").stat().st_size > 10_000
    (tmp_path / "seed1" / "sb3" / "curve.json").unlink()
    assert cli.main(["analyse", "walker", str(tmp_path / "seed0"), str(tmp_path / "seed1")]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and err.endswith("no sb3/curve.json; `emcluster bench walker --records "
                                            f"{tmp_path / 'seed1'}` keeps both sides there)")
