"""The Atari task set: the Machado et al. / Dopamine preprocessing on real ALE games."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.tasks import make_task_set
from emcluster_dist.tasks.atari import AtariEnv, area_weights
from emcluster_dist.tasks.atari_scores import REFERENCE_SCORES, human_normalised

from conftest import check_env_strictly


pytest.importorskip("ale_py")


def atari(**kw):
    return C.from_dict({"tasks": {"kind": "atari", **kw}}).tasks


def test_area_weights_average_exactly_and_keep_a_constant_image_constant():
    w = area_weights(210, 84)
    assert w.shape == (84, 210) and np.allclose(w.sum(1), 1.0)
    assert np.allclose(w[0, :3], [0.4, 0.4, 0.2])          # 2.5 input rows per output row
    img = np.full((210, 160), 77.0, np.float32)
    assert np.allclose(w @ img @ area_weights(160, 84).T, 77.0)
    np.testing.assert_allclose(area_weights(4, 2), [[0.5, 0.5, 0, 0], [0, 0, 0.5, 0.5]])


def test_the_paper_games_with_their_minimal_action_sets():
    ts = make_task_set(atari())
    assert ts.names[:3] == ("Alien", "Assault", "BankHeist") and len(ts.names) == 12
    assert dict(zip(ts.names, ts.action_counts))["DemonAttack"] == 6
    assert dict(zip(ts.names, ts.action_counts))["Alien"] == 18 and ts.action_space.n == 18
    assert ts.observation_space.shape == (4, 84, 84) and ts.observation_space.dtype == np.uint8


def test_observations_are_a_stack_of_max_pooled_resized_frames_zero_before_the_start():
    cfg = atari(games=["Pong"])
    env = AtariEnv("Pong", cfg)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert (obs[:3] == 0).all() and obs[3].any()            # zeros before the first frame
    obs1, *_ = env.step(0)
    assert (obs1[2] == obs[3]).all() and (obs1[:2] == 0).all()    # the stack shifts by one
    twin = AtariEnv("Pong", cfg)                            # the same game, stepped frame by frame
    twin.reset(seed=3)
    raw = [twin.ale_env.step(0)[0] for _ in range(4)]
    expected = np.clip(np.rint(area_weights(210, 84) @ np.maximum(raw[3], raw[2]).astype(np.float32)
                               @ area_weights(160, 84).T), 0, 255).astype(np.uint8)
    np.testing.assert_array_equal(obs1[3], expected)        # max of the last two frames of the skip, resized


def test_sticky_actions_frame_skip_and_the_episode_cap_are_configured():
    cfg = atari(games=["Pong"], sticky_actions=0.5, frame_skip=3, max_episode_steps=10)
    env = AtariEnv("Pong", cfg)
    assert env.ale_env.unwrapped.ale.getFloat("repeat_action_probability") == pytest.approx(0.5)
    env.reset(seed=0)
    frame0 = env.ale_env.unwrapped.ale.getEpisodeFrameNumber()
    for i in range(10):
        _, _, term, trunc, _ = env.step(0)
        assert not term and trunc == (i == 9)
    assert env.ale_env.unwrapped.ale.getEpisodeFrameNumber() - frame0 == 30


def test_a_lost_life_is_not_a_terminal_and_rewards_are_raw():
    env = AtariEnv("Breakout", atari(games=["Breakout"], sticky_actions=0.0))
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    for t in range(2000):
        _, r, term, trunc, info = env.step(1 if t % 10 == 0 else int(rng.integers(4)))   # FIRE serves the ball
        assert r == int(r) and r >= 0                       # the raw score (1, 4 or 7 per brick), not clipped
        if info["lives"] < 5:
            assert not term
            return
    pytest.fail("no life was lost in 2000 steps")


def test_every_game_passes_the_gymnasium_env_checker_and_renders():
    cfg = atari(games=["Pong"])
    env = AtariEnv("Pong", cfg, render_mode="rgb_array")
    check_env_strictly(env)
    env.reset(seed=0)
    assert env.render().shape == (210, 160, 3)


@pytest.mark.slow
def test_the_vector_env_plays_what_the_single_env_pipeline_plays_with_sticky_actions_off():
    """ale-py's AtariVectorEnv (C++ preprocessing, what every hot loop plays through) against AtariEnv
    (the numpy pipeline) on the same actions: the same rewards and episode ends on every game; frames
    equal up to the area resize's rounding."""
    cfg = C.load("configs/atari12.yaml", ["tasks.sticky_actions=0.0", "tasks.max_episode_steps=100"])
    ts = make_task_set(cfg.tasks)
    batch = ts.make_batch_env("eval", 1)
    pixels = equal = within_one = episodes = 0
    for task in range(len(ts.names)):
        env, rng = ts.make_env(task, "eval"), np.random.default_rng(task)
        frames = [(env.reset(seed=7)[0], batch.reset(0, task, 7))]
        for t in range(230):
            a = int(rng.integers(ts.action_counts[task]))
            single = env.step(a)
            obs, reward, terminated, truncated = batch.step(np.array([0]), np.array([a]))
            assert (single[1], single[2], single[3]) == (reward[0], terminated[0], truncated[0]), (ts.names[task], t)
            frames.append((single[0], obs[0]))
            if single[2] or single[3]:
                episodes += 1
                frames.append((env.reset(seed=t)[0], batch.reset(0, task, t)))
        for ours, theirs in frames:
            d = np.abs(ours.astype(int) - theirs)
            pixels, equal, within_one = pixels + d.size, equal + (d == 0).sum(), within_one + (d <= 1).sum()
    assert episodes >= 2 * len(ts.names)              # the cap (100 steps) truncates alike, resets agree
    assert equal / pixels > 0.999 and within_one / pixels > 0.9999


def test_human_normalised_score():
    assert human_normalised("Alien", 227.8) == 0.0
    assert human_normalised("Alien", 7127.7) == pytest.approx(1.0)
    # Atari-57, by hand from the published table: (score - random) / (human - random)
    assert human_normalised("Pong", 0.0) == pytest.approx(20.7 / 35.3)                 # random -20.7, human 14.6
    assert human_normalised("Breakout", 30.5) == pytest.approx(1.0)                     # 1.7, 30.5
    assert human_normalised("MontezumaRevenge", 4753.3 / 2) == pytest.approx(0.5)       # 0.0, 4753.3
    assert human_normalised("Skiing", -4336.9) == pytest.approx(1.0)                    # -17098.1, -4336.9
    assert human_normalised("VideoPinball", 17667.9) == pytest.approx(1.0)              # 16256.9, 17667.9
    assert human_normalised("NoSuchGame", 1.0) is None


def test_the_reference_scores_cover_atari_57_under_alepy_names():
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)
    ale_games = {k.split("/")[1].split("-")[0] for k in gym.registry if k.startswith("ALE/")}
    assert len(REFERENCE_SCORES) == 57 and set(REFERENCE_SCORES) <= ale_games
    assert {"Jamesbond", "Riverraid", "UpNDown", "Qbert", "Hero"} <= set(REFERENCE_SCORES)
    assert all(human != random for random, human in REFERENCE_SCORES.values())


def test_config_checks():
    with pytest.raises(C.ConfigError, match=r"tasks.games\[1\]: .Pong. repeats tasks.games\[0\]"):
        atari(games=["Pong", "Pong"])
    with pytest.raises(C.ConfigError, match=r"tasks.games\[1\]: Environment `Pongg` doesn't exist.*Did you mean: `Pong`"):
        make_task_set(atari(games=["Pong", "Pongg"]))


@pytest.mark.slow
def test_the_paper_baselines_hold_as_many_trainable_parameters_as_em(capsys):
    """Paper A.4: atari12 (EM, n = 4), atari12_ppt and atari12_multihead, each network scaled so that
    the trainable parameters summed over the policies match; a per-game policy counts its own head."""
    from emcluster_dist.cli import agent_parameters, load_config, make_algorithm, print_size

    totals, loaded = {}, {}
    for name in ("atari12", "atari12_ppt", "atari12_multihead"):
        cfg, ts = loaded[name] = load_config(name, [])
        totals[cfg.em.strategy] = agent_parameters(cfg, ts, make_algorithm(cfg.algorithm, ts))
    assert totals["em"] == (4, 7_867_880)
    assert totals["per_task"][0] == 12 and totals["single"][0] == 1
    for n, total in totals.values():
        assert abs(total / totals["em"][1] - 1) < 0.005
    print_size(*loaded["atari12_ppt"])
    # the memory a policy's frame replay can fill: a ring per game, one for a per-task policy
    from emcluster_dist.frame_replay import frame_ring_bytes
    from emcluster_dist.learner import replay_spec

    ring = frame_ring_bytes(300_000, (84, 84))
    # with the replay on disk (the default): the log rows a replay actor holds until a segment is
    # written (replay.segment_rows, 10,000 in the shipped Atari configs), two frames each, and their copy
    pending = 4 * 10_000 * 84 * 84
    assert replay_spec(*loaded["atari12"]).nbytes == 12 * ring + pending
    assert replay_spec(*loaded["atari12_ppt"]).nbytes == ring + pending
    assert replay_spec(*loaded["atari12_multihead"]).nbytes == 12 * ring + pending
    assert replay_spec(*load_config("atari12", ["replay.persist=false"])).nbytes == 12 * ring
    out = capsys.readouterr().out
    assert "agent: 12 policies (per_task), 7,862,360 trainable parameters in all" in out
    assert "replay: each policy's replay actor asks Ray for 2.24 GiB, on its learner's node" in out


@pytest.mark.slow
def test_a_learner_fills_one_frame_ring_per_played_game_and_updates():
    from emcluster_dist.learner import Learner

    from conftest import CONFIGS

    cfg = C.load(CONFIGS / "atari_smoke.yaml", ["tasks.games=[SpaceInvaders, DemonAttack, Pong]",
                                                "tasks.max_episode_steps=100", "algorithm.min_replay=100",
                                                "em.steps_per_m_step=300"])
    learner = Learner(cfg, 0)
    result = learner.train(0, np.array([0, 1, 1]))                # policy 0 holds SpaceInvaders only
    rings = learner.replay.service.rings
    assert rings[0] is not None and rings[1] is None and rings[2] is None   # only the played game's ring exists
    assert len(rings[0]) == result.env_steps + result.episodes    # a frame per step, a last frame per episode
    assert result.metrics["updates"] == (result.env_steps - 100) // 4
    assert "quantile_loss" in result.metrics
