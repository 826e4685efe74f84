"""Batched play: the numpy batch environments, the batched E-step and its common random numbers."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.algorithms import make_algorithm
from emcluster_dist.evaluator import Evaluator, eval_batch_size, start_seed
from emcluster_dist.rollout import batch_groups, pairs_per_batch, play_greedy
from emcluster_dist.tasks import make_task_set
from emcluster_dist.tasks.batch import SerialBatchEnv, make_batch_env

from conftest import CONFIGS


PENDULUM_SMALL = ["tasks.lengths=[0.6,1.0,1.4]", "em.eval_episodes=4", "tasks.eval_max_steps=60"]


def _random_actions(task_set, rng, n):
    if task_set.kind == "pendulum":
        return rng.uniform(-2.5, 2.5, (n, 1)).astype(np.float32)      # out of range too: the clip is part of it
    return rng.integers(task_set.action_space.n, size=n)


@pytest.mark.parametrize("name", ["chain.yaml", "corner_grid.yaml", "pendulum.yaml"])
def test_a_batch_env_equals_its_single_environments_step_by_step(name):
    """Slots on different tasks, restarted at different times, against one single env per episode."""
    task_set = make_task_set(C.load(CONFIGS / name).tasks)
    n_tasks, n = len(task_set.names), 5
    batch = make_batch_env(task_set, "train", n)
    rng = np.random.default_rng(0)
    singles, seeds, episodes, compared = [None] * n, iter(range(1000, 10_000)), 0, 0
    for slot in range(n):
        task, seed = int(rng.integers(n_tasks)), next(seeds)
        singles[slot] = (task_set.make_env(task, "train"), task)
        first = batch.reset(slot, task, seed)
        np.testing.assert_array_equal(first, singles[slot][0].reset(seed=seed)[0])
    while episodes < 3 * n:
        live = np.flatnonzero(rng.random(n) < 0.8)      # an idle slot is not stepped
        if not live.size:
            continue
        actions = _random_actions(task_set, rng, live.size)
        obs, reward, terminated, truncated = batch.step(live, actions)
        for row, slot in enumerate(live):
            o, r, term, trunc, _ = singles[slot][0].step(actions[row])
            np.testing.assert_array_equal(obs[row], o)
            assert (reward[row], terminated[row], truncated[row]) == (r, term, trunc)
            compared += 1
            if term or trunc:
                episodes += 1
                task, seed = int(rng.integers(n_tasks)), next(seeds)
                singles[slot] = (task_set.make_env(task, "train"), task)
                np.testing.assert_array_equal(batch.reset(slot, task, seed), singles[slot][0].reset(seed=seed)[0])
    assert compared > 100


def test_the_pendulum_follows_gymnasiums_own_step():
    from gymnasium.envs.classic_control.pendulum import PendulumEnv

    task_set = make_task_set(C.load(CONFIGS / "pendulum.yaml").tasks)
    rng = np.random.default_rng(1)
    worst = 0.0
    for task, length in enumerate(task_set.cfg.lengths):
        ours, theirs = task_set.make_env(task, "eval"), PendulumEnv(g=task_set.cfg.gravity)
        theirs.l = length
        np.testing.assert_array_equal(ours.reset(seed=task)[0], theirs.reset(seed=task)[0])
        for _ in range(200):
            a = rng.uniform(-2.5, 2.5, 1).astype(np.float32)
            (o1, r1, *_), (o2, r2, *_) = ours.step(a), theirs.step(a)
            worst = max(worst, abs(r1 - r2), float(np.abs(o1 - o2).max()))
    assert worst < 1e-8


def test_pairs_per_batch_and_groups():
    assert pairs_per_batch(140, 20) == 7 and pairs_per_batch(140, 5) == 28 and pairs_per_batch(16, 3) == 5
    assert pairs_per_batch(8, None) == 8 and pairs_per_batch(1, 20) == 1 and pairs_per_batch(4, 20) == 1
    assert batch_groups(range(12), 5) == [[0, 1, 2, 3, 4], [5, 6, 7, 8, 9], [10, 11]]
    assert batch_groups([3, 7], 8) == [[3, 7]]


def test_work_items_bundle_whole_batches_about_two_per_evaluator():
    from emcluster_dist.evaluator import work_items

    pairs = [(p, t) for p in range(2) for t in range(12)]
    # batches of 5: [0-4] [5-9] [10, 11]; 4 evaluators want 4 items per policy, and there are 3 batches
    assert work_items(pairs, 5, 4) == [(0, [0, 1, 2, 3, 4]), (0, [5, 6, 7, 8, 9]), (0, [10, 11]),
                                       (1, [0, 1, 2, 3, 4]), (1, [5, 6, 7, 8, 9]), (1, [10, 11])]
    assert work_items(pairs, 5, 2) == [(0, [0, 1, 2, 3, 4]), (0, [5, 6, 7, 8, 9, 10, 11]),
                                       (1, [0, 1, 2, 3, 4]), (1, [5, 6, 7, 8, 9, 10, 11])]
    assert work_items(pairs, 2, 2) == [(0, list(range(6))), (0, list(range(6, 12))),
                                       (1, list(range(6))), (1, list(range(6, 12)))]
    assert work_items(pairs, 5, 1) == [(0, list(range(12))), (1, list(range(12)))]
    # a subset of a policy's tasks (the baselines' diagonal) is batched as given
    assert work_items([(0, 0), (1, 1), (1, 5)], 5, 8) == [(0, [0]), (1, [1, 5])]


class RecordingStarts(SerialBatchEnv):
    """A serial batch env that records each episode's (task, seed)."""

    def __init__(self, *args):
        super().__init__(*args)
        self.starts = []

    def reset(self, slot, task, seed):
        self.starts.append((task, seed))
        return super().reset(slot, task, seed)


def test_every_policy_faces_the_same_start_states_in_an_e_step():
    cfg = C.load(CONFIGS / "pendulum.yaml", PENDULUM_SMALL)
    ev = Evaluator(cfg)
    seen = {}
    for policy in (0, 1, 2):
        ev.env = RecordingStarts(ev.task_set, "eval", ev.n_envs)
        state = make_algorithm(cfg.algorithm, ev.task_set, seed=policy).get_state()
        ev.evaluate(5, policy, state, [0, 1, 2])
        seen[policy] = sorted(ev.env.starts)
    assert seen[0] == seen[1] == seen[2]
    assert len(seen[0]) == 3 * 4 and len({s for _, s in seen[0]}) == 12
    assert (0, start_seed(cfg.seed, 5, 0, 0)) in seen[0]
    assert start_seed(cfg.seed, 6, 0, 0) != start_seed(cfg.seed, 5, 0, 0)     # a new draw every E-step


def _scores(cfg, policy_seed, tasks, iteration=0):
    ev = Evaluator(cfg)
    state = make_algorithm(cfg.algorithm, ev.task_set, seed=policy_seed).get_state()
    return ev.evaluate(iteration, 0, state, tasks)


def test_batched_play_scores_what_one_environment_at_a_time_scores():
    """TD3 acts deterministically, so the batch changes nothing but the float order of the forward pass."""
    cfg_b = C.load(CONFIGS / "pendulum.yaml", PENDULUM_SMALL)
    cfg_1 = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM_SMALL, "runtime.envs_per_actor=1"])
    batched, single = _scores(cfg_b, 3, [0, 1, 2]), _scores(cfg_1, 3, [0, 1, 2])
    assert Evaluator(cfg_b).n_envs == 140 and Evaluator(cfg_1).n_envs == 1
    for b, s in zip(batched, single, strict=True):
        assert (b.task, b.episodes, b.steps) == (s.task, s.episodes, s.steps) == (b.task, 4, 240)
        assert b.mean_return == pytest.approx(s.mean_return, rel=1e-5)


def test_a_step_budget_plays_each_tasks_episodes_one_after_another():
    over = [*PENDULUM_SMALL, "em.eval_steps=130", "runtime.envs_per_actor=8"]
    batched = _scores(C.load(CONFIGS / "pendulum.yaml", over), 3, [0, 1, 2])
    single = _scores(C.load(CONFIGS / "pendulum.yaml", [*over, "runtime.envs_per_actor=1"]), 3, [0, 1, 2])
    for b, s in zip(batched, single, strict=True):
        # 60-step episodes until 130 steps: three, as one environment plays them
        assert (b.episodes, b.steps) == (s.episodes, s.steps) == (3, 180)
        assert b.mean_return == pytest.approx(s.mean_return, rel=1e-5)


def test_a_step_budget_with_fewest_episodes_plays_on_until_it_has_them():
    """em.held_out_episodes: a budget shorter than an episode would score a pair on one episode; the
    request's min_episodes plays whole episodes on (the budget still counts, the first episodes are
    the same ones)."""
    from emcluster_dist.types import EvalRequest

    cfg = C.load(CONFIGS / "pendulum.yaml", [*PENDULUM_SMALL, "em.eval_steps=50", "runtime.envs_per_actor=8"])
    ev = Evaluator(cfg)
    state = make_algorithm(cfg.algorithm, ev.task_set, seed=3).get_state()
    budget = ev.evaluate(0, 0, state, [0, 1], EvalRequest(3, 50))
    fewest = ev.evaluate(0, 0, state, [0, 1], EvalRequest(3, 50, min_episodes=4))
    longer = ev.evaluate(0, 0, state, [0, 1], EvalRequest(3, 200, min_episodes=2))
    for b, f, l in zip(budget, fewest, longer, strict=True):
        assert (b.episodes, b.steps) == (1, 60) and (f.episodes, f.steps) == (4, 240)   # 60-step episodes
        assert (l.episodes, l.steps) == (4, 240)                 # the budget binds when it asks for more
        assert f.episode_returns[:1] == b.episode_returns and f.episode_returns == l.episode_returns


def test_same_config_same_scores_and_groups_do_not_depend_on_the_call():
    cfg = C.load(CONFIGS / "corner_grid.yaml", ["runtime.envs_per_actor=4"])
    whole = _scores(cfg, 0, list(range(12)), iteration=3)
    again = _scores(cfg, 0, list(range(12)), iteration=3)
    assert whole == again
    # an evaluator handed the groups one by one (as the Ray pool hands out items) scores the same
    per_batch = pairs_per_batch(4, cfg.em.eval_episodes)
    pieces = [r for g in batch_groups(range(12), per_batch) for r in _scores(cfg, 0, g, iteration=3)]
    assert pieces == whole


class ScriptedLengths:
    """A batch env whose episode from seed s on task t lasts 5 + (7 * s + 3 * t) % 40 steps, one point a
    step; it counts every step played."""

    def __init__(self, n: int):
        self.n, self.played = n, 0
        self.left = np.zeros(n, np.int64)

    def reset(self, slot, task, seed):
        self.left[slot] = 5 + (7 * seed + 3 * task) % 40
        return np.zeros(1, np.float32)

    def step(self, live, actions):
        self.played += len(live)
        self.left[live] -= 1
        return np.zeros((len(live), 1), np.float32), np.ones(len(live)), self.left[live] == 0, np.zeros(len(live), bool)


class Still:
    """An algorithm that always plays action 0 and counts its forward passes."""

    def __init__(self):
        self.passes = 0

    def act_batch(self, obs, tasks, explore, rng):
        self.passes += 1
        return np.zeros(len(tasks), np.int64)


def _one_at_a_time(task, seed_of, budget, min_episodes=0):
    """(episodes, steps) of whole episodes one after another until `budget` steps and `min_episodes`."""
    steps = episodes = 0
    while steps < budget or episodes < min_episodes:
        steps += 5 + (7 * seed_of(task, episodes) + 3 * task) % 40
        episodes += 1
    return episodes, steps


@pytest.mark.parametrize("budget,min_episodes", [(60, 0), (130, 0), (25, 3), ([40, 200, 90, 10, 300], 0)])
def test_playing_ahead_counts_the_episodes_one_at_a_time_play_counts_and_keeps_slots_busy(budget, min_episodes):
    """runtime.eval_batch queue: slots that would idle play likely next episodes ahead; a score
    counts exactly the shortest prefix of episodes that reaches the budget (the others are dropped),
    so the episodes, steps and returns are those of one environment playing them in turn."""
    def seed_of(task, j):
        return 11 * task + j

    tasks = [0, 1, 2, 3, 4]
    budgets = budget if isinstance(budget, list) else [budget] * len(tasks)
    got = {}
    for ahead in (False, True):
        env, algo = ScriptedLengths(8), Still()
        plays = play_greedy(algo, env, tasks, seed_of, np.random.default_rng(0), episodes=None,
                            step_budget=budget, min_episodes=min_episodes, ahead=ahead)
        for task, play, b in zip(tasks, plays, budgets, strict=True):
            assert (play.episodes, play.steps) == _one_at_a_time(task, seed_of, b, min_episodes)
            assert play.returns == [5 + (7 * seed_of(task, j) + 3 * task) % 40 for j in range(play.episodes)]
        got[ahead] = (algo.passes, env.played, sum(p.steps for p in plays))
    (passes, played, counted), (passes_ahead, played_ahead, counted_ahead) = got[False], got[True]
    assert counted == counted_ahead == played               # one at a time plays only what counts
    assert passes_ahead < passes                            # ahead: fewer passes, each fuller
    assert played_ahead <= 1.25 * counted                   # little played ahead for nothing


def test_a_queued_e_step_scores_what_fixed_batches_score_with_deterministic_actions():
    """TD3 acts without draws: a policy's tasks queued on the slots and played ahead score exactly
    what fixed batches score, in fewer forward passes."""
    over = [*PENDULUM_SMALL, "em.eval_steps=130", "runtime.envs_per_actor=2", "tasks.lengths=[0.6,0.8,1.0,1.2,1.4]"]
    passes, scores = {}, {}
    for mode in ("fixed", "queue"):
        ev = Evaluator(C.load(CONFIGS / "pendulum.yaml", [*over, f"runtime.eval_batch={mode}"]))
        act, calls = ev.algo.act_batch, []
        ev.algo.act_batch = lambda *a: (calls.append(1), act(*a))[1]
        state = make_algorithm(ev.cfg.algorithm, ev.task_set, seed=3).get_state()
        scores[mode], passes[mode] = ev.evaluate(0, 0, state, list(range(5))), len(calls)
    assert eval_batch_size(C.load(CONFIGS / "pendulum.yaml", [*over, "runtime.eval_batch=queue"]), n_tasks=5) == 5
    for f, q in zip(scores["fixed"], scores["queue"], strict=True):
        assert (f.task, f.episodes, f.steps) == (q.task, q.episodes, q.steps) == (f.task, 3, 180)
        assert f.mean_return == pytest.approx(q.mean_return, rel=1e-5)
    assert passes["queue"] < passes["fixed"]


def test_play_greedy_counts_episodes_and_steps_per_task():
    cfg = C.load(CONFIGS / "chain.yaml")
    task_set = make_task_set(cfg.tasks)
    algo = make_algorithm(cfg.algorithm, task_set)
    env = make_batch_env(task_set, "eval", 3)
    plays = play_greedy(algo, env, [0, 1], lambda t, j: 0, np.random.default_rng(0), episodes=5)
    for play in plays:
        assert play.episodes == 5 == len(play.returns) and play.skipped == 0
        assert play.steps >= 5 * 25        # the goal is 25 cells away from the start


def test_a_learner_on_several_environments_keeps_the_update_schedule_and_whole_episodes():
    from emcluster_dist.learner import Learner

    over = ["tasks.lengths=[0.8,1.2]", "tasks.train_max_steps=100", "em.steps_per_m_step=450",
            "algorithm.warmup_steps=200", "algorithm.batch_size=32", "runtime.train_envs_per_actor=4"]
    learner = Learner(C.load(CONFIGS / "pendulum.yaml", over), 0)
    result = learner.train(0, np.array([0, 0]))
    # four environments start episodes while fewer than 450 steps are played: 8 whole 100-step episodes
    assert (result.env_steps, result.episodes) == (800, 8)
    assert result.metrics["updates"] == 800 - 200 == learner.algo.updates      # update_rate 1 after warm-up
    assert len(learner.replay) == 800
    again = Learner(C.load(CONFIGS / "pendulum.yaml", over), 0).train(0, np.array([0, 0]))
    assert again.mean_episode_return == result.mean_episode_return


def test_a_collector_on_several_environments_carries_its_episodes_over_rounds():
    from emcluster_dist.collector import Collector
    from emcluster_dist.replay import LocalReplay, ReplayServer

    over = ["tasks.lengths=[0.8,1.2]", "tasks.train_max_steps=30", "runtime.train_envs_per_actor=3"]
    cfg = C.load(CONFIGS / "pendulum.yaml", over)
    replay = LocalReplay(ReplayServer(1000, (3,), (1,)))
    c = Collector(cfg, 0, 0, replay)
    state = c.algo.acting_state()
    first = c.collect(0, np.array([0, 0]), state, 40)
    assert first.steps == 42 and not first.finished and first.returns == []   # 14 steps of 3 environments
    last = c.collect(0, np.array([0, 0]), state, 40, finish=True)
    assert last.finished and len(last.returns) == 3 and first.steps + last.steps == 3 * 30
    assert sum(n for _, n in first.task_steps + last.task_steps) == 90


def test_a_batched_iqn_learner_stores_each_environments_episodes_whole():
    """Three environments' episodes interleave step by step; each ring still holds unbroken episodes."""
    from emcluster_dist.learner import Learner

    def played(envs):
        cfg = C.load(CONFIGS / "atari_smoke.yaml", ["tasks.max_episode_steps=20", f"runtime.train_envs_per_actor={envs}"])
        learner = Learner(cfg, 0)
        got = learner.train(0, np.array([0, 0]), budget=100)      # under min_replay: no updates
        return got, learner.replay.service

    got, replay = played(3)
    assert replay.held_steps() == 0 and got.episodes == 6 and got.env_steps == 120    # 3 x 2 episodes of 20
    rows = 0
    for ring in replay.rings:
        if ring is None:
            continue
        n = len(ring)
        rows += n
        # each episode: positions 0..20 in one run, transitions from rows 0..19, the last frame starts none
        assert ring.pos[:n].tolist() == list(range(21)) * (n // 21)
        assert ring.starts[:n].tolist() == ([True] * 20 + [False]) * (n // 21)
    assert rows == got.env_steps + got.episodes
    again, replay_again = played(3)
    assert (again.env_steps, again.episodes, again.mean_episode_return) == (got.env_steps, got.episodes, got.mean_episode_return)
    for a, b in zip(replay.rings, replay_again.rings):
        assert (a is None) == (b is None)
        if a is not None:
            np.testing.assert_array_equal(a.frames[:len(a)], b.frames[:len(b)])
            np.testing.assert_array_equal(a.action[:len(a)], b.action[:len(b)])


def test_a_batched_writer_sends_each_environment_under_its_own_stream():
    from emcluster_dist.frame_replay import FrameReplayServer
    from emcluster_dist.runtime.replay_client import RemoteReplay
    from emcluster_dist.types import Transition

    class Method:
        def __init__(self, calls, name):
            self.calls, self.name = calls, name

        def remote(self, *args, **kwargs):
            self.calls.append((self.name, args, kwargs))

    class Actor:
        def __init__(self):
            self.calls = []
            for name in ("add", "abandon", "reset_stream", "sample"):
                setattr(self, name, Method(self.calls, name))

    actor = Actor()
    client = RemoteReplay(actor, FrameReplayServer, chunk=100, prefetch=1, stream=4)
    frame = np.zeros((4, 2, 2), np.uint8)
    for step, slot in enumerate([0, 1, 0, 2, 1]):
        client.add(Transition(frame + step, step, 1.0, frame, False, False, 0, slot))
    client.flush()
    client.abandon_episode(0, 2)
    adds = [(kw["stream"], args[0].action.tolist()) for name, args, kw in actor.calls if name == "add"]
    assert actor.calls[0] == ("reset_stream", (4,), {})
    assert adds == [((4, 0), [0, 2]), ((4, 1), [1, 4]), ((4, 2), [3])]
    assert actor.calls[-1] == ("abandon", (0, (4, 2)), {})


def test_refused_inference_precisions():
    with pytest.raises(C.ConfigError, match="runtime.inference_dtype: float16 acting needs CUDA"):
        C.load(CONFIGS / "atari_smoke.yaml", ["runtime.inference_dtype=float16"])
    with pytest.raises(C.ConfigError, match="runtime.inference_dtype: tabular_q has no precision"):
        C.load(CONFIGS / "corner_grid.yaml", ["runtime.inference_dtype=bfloat16"])


def test_auto_precision_is_bfloat16_only_where_the_hardware_has_it_natively(tmp_path, monkeypatch):
    from emcluster_dist import precision
    from emcluster_dist.evaluator import Evaluator

    amd = "flags\t\t: fpu sse2 avx avx2 fma bmi2\n"
    intel = "flags\t\t: fpu sse2 avx avx2 avx512f avx512_bf16 amx_bf16 amx_tile amx_int8\n"
    (tmp_path / "amd").write_text(f"processor\t: 0\n{amd}")
    (tmp_path / "intel").write_text(f"processor\t: 0\n{intel}")
    assert precision.cpu_flags(tmp_path / "amd") == {"fpu", "sse2", "avx", "avx2", "fma", "bmi2"}
    assert precision.cpu_flags(tmp_path / "missing") == set()
    assert precision.choose("auto", "cpu", precision.cpu_flags(tmp_path / "amd")) == precision.Choice(
        "float32", "auto: the CPU has no amx_bf16 or avx512_bf16")
    assert precision.choose("auto", "cpu", precision.cpu_flags(tmp_path / "intel")).dtype == "bfloat16"
    assert precision.choose("auto", "cpu", {"avx512_bf16"}) == precision.Choice("bfloat16", "auto: the CPU has avx512_bf16")
    # CUDA: bfloat16 only from compute capability 8.0 (Ampere on); a T4 (7.5) or V100 (7.0) emulates it
    assert precision.choose("auto", "cuda", set(), (9, 0)) == precision.Choice(
        "bfloat16", "auto: a CUDA device of compute capability 9.0")
    assert precision.choose("auto", "cuda", set(), (8, 0)).dtype == "bfloat16"
    assert precision.choose("auto", "cuda", set(), (7, 5)) == precision.Choice(
        "float32", "auto: a CUDA device of compute capability 7.5, below 8.0 (no native bfloat16)")
    assert precision.choose("auto", "cuda", set(), (7, 0)).dtype == "float32"
    assert precision.choose("bfloat16", "cpu", set()) == precision.Choice("bfloat16", "as configured")
    assert precision.choose("float32", "cpu", {"amx_bf16"}).dtype == "float32"
    # an evaluator of the default config acts in what its CPU's flags choose
    cfg = C.load(CONFIGS / "atari_smoke.yaml")
    assert cfg.runtime.inference_dtype == "auto"
    read = precision.cpu_flags
    for name, want in (("amd", "float32"), ("intel", "bfloat16")):
        monkeypatch.setattr(precision, "cpu_flags", lambda path=tmp_path / name: read(path))
        evaluator = Evaluator(cfg)
        assert evaluator.acting.dtype == want and evaluator.algo.inference_dtype == want
    # a table takes auto (and float32), nothing else
    assert C.load(CONFIGS / "corner_grid.yaml").runtime.inference_dtype == "auto"


def test_atari_plays_in_two_lanes_deterministically_within_the_step_budget():
    """Two games on four slots: even and odd slots step in ale-py's threads in turn (`send`/`recv`)."""
    cfg = C.load(CONFIGS / "atari_smoke.yaml", ["em.eval_steps=60", "tasks.max_episode_steps=50",
                                                 "runtime.envs_per_actor=4"])
    ev = Evaluator(cfg)
    assert hasattr(ev.env, "send") and eval_batch_size(cfg) == 4
    state = make_algorithm(cfg.algorithm, ev.task_set, seed=0).get_state()
    first, again = ev.evaluate(1, 0, state, [0, 1]), ev.evaluate(1, 0, state, [0, 1])
    assert first == again
    for r in first:      # 50-step episodes one after another until 60 steps: two of them
        assert (r.episodes, r.steps) == (2, 100)
    # queued on the lanes and played ahead: as deterministic, the same episodes
    queued = Evaluator(C.load(CONFIGS / "atari_smoke.yaml", ["em.eval_steps=60", "tasks.max_episode_steps=50",
                                                              "runtime.envs_per_actor=4", "runtime.eval_batch=queue"]))
    q_first, q_again = queued.evaluate(1, 0, state, [0, 1]), queued.evaluate(1, 0, state, [0, 1])
    assert q_first == q_again and [(r.episodes, r.steps) for r in q_first] == [(2, 100), (2, 100)]


@pytest.mark.gpu
def test_evaluators_on_cuda_score_what_the_cpu_scores_and_act_in_bfloat16_there():
    """runtime.evaluator_gpus puts the acting network on CUDA; TD3 acts deterministically, so the
    scores match the CPU's up to float order, and IQN's bfloat16 copy lives on the device."""
    import torch

    over = [*PENDULUM_SMALL, "runtime.evaluator_gpus=1"]
    cpu, gpu = _scores(C.load(CONFIGS / "pendulum.yaml", PENDULUM_SMALL), 2, [0, 1]), \
        _scores(C.load(CONFIGS / "pendulum.yaml", over), 2, [0, 1])
    for a, b in zip(cpu, gpu, strict=True):
        assert (a.episodes, a.steps) == (b.episodes, b.steps)
        assert b.mean_return == pytest.approx(a.mean_return, rel=1e-3)
    cfg = C.load(CONFIGS / "atari_smoke.yaml", ["runtime.evaluator_gpus=1", "runtime.inference_dtype=bfloat16"])
    ev = Evaluator(cfg)
    obs = np.random.default_rng(0).integers(0, 255, (4, *ev.task_set.observation_space.shape), dtype=np.uint8)
    actions = ev.algo.act_batch(obs, np.array([0, 1, 0, 1]), False, np.random.default_rng(0))
    assert ev.algo._acting.fc.weight.is_cuda and ev.algo._acting.fc.weight.dtype == torch.bfloat16
    assert ((actions >= 0) & (actions < np.array(ev.task_set.action_counts)[[0, 1, 0, 1]])).all()
