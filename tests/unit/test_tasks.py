import math

import numpy as np
import pytest

from emcluster_dist.tasks.chain import ChainTasks
from emcluster_dist.tasks.corner_grid import CornerGridTasks
from emcluster_dist.tasks.pendulum import PendulumTasks
from emcluster_dist import config as C
from emcluster_dist.tasks import TASK_SETS, make_task_set

from conftest import check_env_strictly



def chain(**kw):
    return make_task_set(ChainTasks(**kw))


def grid(**kw):
    return make_task_set(CornerGridTasks(**kw))


def rollout(env, actions):
    env.reset(seed=0)
    return [env.step(a) for a in actions]


@pytest.mark.parametrize("kind", list(TASK_SETS))
def test_every_task_passes_the_gymnasium_env_checker(kind):
    # Atari: three of the twelve games (each game's preprocessing is the same code; test_atari covers the games)
    ts = make_task_set(C.TASK_CONFIGS[kind](games=["Alien", "Pong", "Zaxxon"]) if kind == "atari"
                       else C.TASK_CONFIGS[kind]())
    for task in range(len(ts.names)):
        for mode in ("train", "eval"):
            env = ts.make_env(task, mode)
            # gym: gymnasium.make's own wrappers (time limit, order checks) around its registered env
            check_env_strictly(env.unwrapped if kind == "gym" else env)


def test_registry_matches_the_config_kinds():
    assert set(TASK_SETS) == set(C.TASK_CONFIGS)


def test_chain_task_order_and_names_follow_the_reference():
    ts = chain()
    assert ts.names == ("right_k16", "left_k16", "right_goal_only", "left_goal_only", "right_k2", "left_k2",
                        "right_k4", "left_k4", "right_k8", "left_k8")
    assert ts.true_clusters() == [0, 1] * 5


def test_chain_right_k4_rewards_walking_to_the_goal():
    ts = chain()
    steps = rollout(ts.make_env(ts.names.index("right_k4"), "eval"), [1] * 25)
    expected = {28: 1 / 22, 32: 1 / 18, 36: 1 / 14, 40: 1 / 10, 44: 1 / 6, 48: 1 / 2}
    for pos, (obs, r, term, trunc, _) in zip(range(26, 51), steps):
        assert obs == pos
        want = -0.1 + expected.get(pos, 0.0) + (20.0 if pos == 50 else 0.0)
        assert r == pytest.approx(want)
        assert term == (pos == 50) and not trunc
    assert sum(s[1] for s in steps) == pytest.approx(18.439, abs=1e-3)


def test_chain_wrong_side_is_negative_and_walls_clamp():
    ts = chain()
    steps = rollout(ts.make_env(ts.names.index("right_k2"), "eval"), [0] * 27)
    assert steps[0][0] == 24 and steps[0][1] == pytest.approx(-0.1 - 1 / 26)   # 24 is even, wrong side
    assert steps[1][0] == 23 and steps[1][1] == pytest.approx(-0.1)
    assert [s[0] for s in steps[-3:]] == [0, 0, 0]                              # clamped at the left wall
    assert steps[-1][1] == pytest.approx(-0.1 - 1 / 50)


def test_chain_time_limit_truncates_and_does_not_terminate():
    env = chain(eval_max_steps=4).make_env(0, "eval")
    steps = rollout(env, [0, 1, 0, 1])
    assert [(s[2], s[3]) for s in steps] == [(False, False)] * 3 + [(False, True)]


def test_chain_optimal_returns_match_the_reference_numbers():
    ts = chain()
    got = {n: round(ts.optimal_return(i), 2) for i, n in enumerate(ts.names)}
    assert got == {"right_goal_only": 17.5, "left_goal_only": 17.5, "right_k16": 18.06, "left_k16": 17.56,
                   "right_k8": 18.16, "left_k8": 17.73, "right_k4": 18.44, "left_k4": 18.11,
                   "right_k2": 19.05, "left_k2": 19.05}


def test_corner_grid_default_goals_and_rewards():
    ts = grid()
    assert len(ts.names) == 12 and ts.start == (3, 3)
    assert ts.true_clusters() == [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3]
    env = ts.make_env(0, "eval")   # goal (0, 0)
    steps = rollout(env, [2, 3, 2, 3, 2, 3])
    cells = [(2, 3), (2, 2), (1, 2), (1, 1), (0, 1), (0, 0)]
    for (obs, r, term, trunc, _), (x, y) in zip(steps, cells):
        assert obs == x + 7 * y
        assert r == pytest.approx(10.0 if (x, y) == (0, 0) else 1 / math.hypot(x, y))
        assert term == ((x, y) == (0, 0)) and not trunc
    assert sum(s[1] for s in steps) == pytest.approx(ts.optimal_return(0))


def test_corner_grid_walls_clamp_and_eval_cut_at_seven_steps():
    env = grid().make_env(6, "eval")   # goal (6, 6)
    steps = rollout(env, [2] * 7)
    assert [s[0] for s in steps] == [2 + 21, 1 + 21, 0 + 21, 21, 21, 21, 21]
    assert steps[3][1] == pytest.approx(1 / math.hypot(6, 3))
    assert [s[3] for s in steps] == [False] * 6 + [True] and not any(s[2] for s in steps)
    assert grid().make_env(6, "train").max_steps == 50


def test_corner_grid_any_size_and_goal_list():
    ts = grid(size=9, goals=[[0, 0], [8, 8], [4, 0]])
    assert ts.start == (4, 4) and ts.names == ("goal_0_0", "goal_8_8", "goal_4_0")
    assert ts.observation_space.n == 81
    assert ts.optimal_return(2) == pytest.approx(sum(1 / d for d in (3, 2, 1)) + 10.0)


def test_envs_are_deterministic_across_resets():
    env = grid().make_env(1, "train")
    a = [s[:4] for s in rollout(env, [0, 1, 2, 3, 3])]
    b = [s[:4] for s in rollout(env, [0, 1, 2, 3, 3])]
    assert a == b and np.isfinite([s[1] for s in a]).all()


def test_pendulum_length_changes_only_the_dynamics():
    ts = make_task_set(PendulumTasks())
    assert ts.names[0] == "length_0.7" and len(ts.names) == 7
    outcomes = []
    for task in (0, 6):
        env = ts.make_env(task, "train")
        env.reset(seed=3)
        env.state = np.array([0.5, -1.0])
        obs, r, term, trunc, _ = env.step(np.array([1.5], dtype=np.float32))
        outcomes.append((obs, r))
        length = ts.cfg.lengths[task]
        thdot = -1.0 + (3 * 10.0 / (2 * length) * np.sin(0.5) + 3.0 / length**2 * 1.5) * 0.05
        assert obs[2] == pytest.approx(thdot, rel=1e-5) and not term and not trunc
    assert outcomes[0][1] == outcomes[1][1] == pytest.approx(-(0.5**2 + 0.1 + 0.001 * 1.5**2))
    assert outcomes[0][0][2] != outcomes[1][0][2]


def test_pendulum_time_limits_truncate():
    ts = make_task_set(PendulumTasks(train_max_steps=5, eval_max_steps=3))
    for mode, limit in (("train", 5), ("eval", 3)):
        steps = rollout(ts.make_env(2, mode), [np.zeros(1, np.float32)] * limit)
        assert [s[3] for s in steps] == [False] * (limit - 1) + [True] and not any(s[2] for s in steps)


def test_the_strict_env_checker_fails_an_observation_outside_the_space():
    import gymnasium as gym
    from gymnasium import spaces

    class Leaves(gym.Env):
        observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        action_space = spaces.Discrete(2)

        def reset(self, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(2, np.float32), {}

        def step(self, action):
            return np.array([5.0, 0.0], np.float32), 0.0, False, False, {}

    with pytest.raises(UserWarning, match="not within the observation space"):
        check_env_strictly(Leaves())


def test_registered_gymnasium_environments_are_tasks_if_they_share_their_spaces():
    ts = make_task_set(C.load(None, ["tasks.kind=gym", "tasks.envs=[Pendulum-v1]", "tasks.eval_max_steps=7"]).tasks)
    assert ts.names == ("Pendulum-v1",) and ts.observation_space.shape == (3,)
    env = ts.make_env(0, "eval")
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, term, trunc, _ = env.step(np.zeros(1, np.float32))
        steps += 1
        if term or trunc:
            break
    assert steps == 7                                            # tasks.eval_max_steps, not the registered 200
    with pytest.raises(C.ConfigError, match=r"tasks.envs\[1\]: BipedalWalker-v3's spaces .* differ from Pendulum-v1's"):
        make_task_set(C.load(None, ["tasks.kind=gym", "tasks.envs=[Pendulum-v1,BipedalWalker-v3]"]).tasks)
    with pytest.raises(C.ConfigError, match=r"tasks.envs\[0\]"):
        make_task_set(C.load(None, ["tasks.kind=gym", "tasks.envs=[NoSuchEnv-v9]"]).tasks)


def test_a_registered_environments_seeded_episode_does_not_depend_on_the_episodes_before_it():
    """gymnasium's BipedalWalker reuses its Box2D world across resets, and the world's history
    changes how contacts resolve: the same seed and policy scored differently after other episodes
    (a resumed run's evaluator had played fewer). Each seeded reset rebuilds the environment."""
    import gymnasium as gym

    weights = np.random.default_rng(1).normal(0, 0.3, (24, 4)).astype(np.float32)

    def episode(env, seed, policy):
        obs, _ = env.reset(seed=seed)
        total = 0.0
        for t in range(1600):
            obs, reward, term, trunc, _ = env.step(policy(obs, t))
            total += reward
            if term or trunc:
                return total, t
        return total, t

    linear = lambda obs, t: np.tanh(obs @ weights)                               # noqa: E731
    noise = np.random.default_rng(0)
    shaky = lambda obs, t: noise.uniform(-1, 1, 4).astype(np.float32)            # noqa: E731
    stock = gym.make("BipedalWalker-v3")
    for seed, policy in ((50, shaky), (51, linear)):
        episode(stock, seed, policy)
    fresh = episode(gym.make("BipedalWalker-v3"), 7, linear)
    assert episode(stock, 7, linear) != fresh                    # gymnasium's own: history leaks in
    ts = make_task_set(C.load("walker_stock").tasks)
    env = ts.make_env(0, "eval")
    for seed, policy in ((50, shaky), (51, linear)):
        episode(env, seed, policy)
    assert episode(env, 7, linear) == fresh
