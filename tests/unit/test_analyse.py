"""emcluster analyse: figures of docs/results.md from finished runs' checkpoints."""

import io
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from emcluster_dist import config as C
from emcluster_dist.em import race_replay

from conftest import CONFIGS, emcluster



def test_a_replayed_race_looks_up_the_episodes_its_rounds_ask_for():
    # task 0: policy 1 is best on the mean (one huge episode late), policy 0 wins the first 10
    # paired episodes by 1; task 1: policy 0 is far ahead from the start
    table = np.zeros((2, 2, 20))
    table[0, 0], table[1, 0] = 1.0, 0.0
    table[1, 0, 15] = 100.0
    table[0, 1], table[1, 1] = 10.0, np.arange(20) % 3 - 5.0
    assert race_replay.full_assignment(table).tolist() == [1, 0]
    first, shipped = race_replay.RULES[0], race_replay.RULES[3]
    chosen, played = race_replay.race(table, first, 2, 0.95)
    assert chosen.tolist() == [0, 0] and played == 4 * 6       # policy 1 leaves both races after 6 episodes
    chosen, played = race_replay.race(table, shipped, 2, 0.95)
    assert chosen.tolist() == [0, 0] and played == 4 * 8       # Bonferroni: after 8 one-signed episodes
    tally = race_replay.replay([table], 2, 0.95)
    assert [(t.agreed, t.races, t.played, t.full) for t in tally.values()] == \
        [(1, 2, 24, 80), (1, 2, 32, 80), (1, 2, 24, 80), (1, 2, 32, 80)]
    # a policy within the margin of the leader stays to the end and the full E-step decides
    near = np.zeros((2, 1, 20))
    near[0, 0], near[1, 0] = -100.0, -100.5
    near[1, 0, 19] = 100.0
    assert race_replay.race(near, first, 2, 0.95)[0].tolist() == [0]
    assert race_replay.race(near, race_replay.RULES[2], 2, 0.95) == (np.array([1]), 40)


def test_unscored_policies_are_not_in_the_race():
    table = np.full((3, 1, 4), np.nan)
    table[0, 0], table[2, 0] = 1.0, 2.0
    assert race_replay.full_assignment(table).tolist() == [2]
    assert race_replay.race(table, race_replay.RULES[3], 2, 0.95) == (np.array([2]), 8)


@pytest.mark.slow
def test_rescoring_a_checkpoint_plays_the_e_step_that_followed_it(tmp_path):
    """Re-scored on the run's own episodes per pair, every kept checkpoint gives the returns its
    E-step recorded (the same start states and action draws); the command prints the rules' table."""
    from emcluster_dist.analyse import rescore
    from emcluster_dist.runner import train
    from emcluster_dist.runtime.inline import InlineWorkers
    from emcluster_dist.tasks import make_task_set

    cfg = C.load(CONFIGS / "corner_grid.yaml", ["em.iterations=6", "em.eval_episodes=6", "observe.tensorboard=false"])
    run = tmp_path / "em-seed0"
    train(cfg, make_task_set(cfg.tasks), run, resume=False, stream=io.StringIO(), workers=InlineWorkers(cfg, 4))
    tables = rescore(run, 6, every=2, stream=io.StringIO())
    recorded = pq.read_table(run / "metrics" / "returns.parquet").to_pydict()
    by_iteration = {}
    for it, task, policy, ret in zip(recorded["iteration"], recorded["task"], recorded["policy"], recorded["return"]):
        by_iteration.setdefault(it, {})[(task, policy)] = ret
    names = make_task_set(cfg.tasks).names
    assert len(tables) == 3                                   # checkpoints 2, 4, 6 of 6 (every 2nd from the newest)
    for it, table in zip((2, 4, 6), tables):
        assert table.shape == (4, len(names), 6)
        for (task, policy), ret in by_iteration[it].items():
            assert table[policy, names.index(task)].mean() == pytest.approx(ret)
    r = emcluster("analyse", "racing", str(run), "--episodes", "6", "--last", "2", timeout=300)
    assert r.returncode == 0, r.stderr
    assert "2 E-steps, 24 races" in r.stdout and "both (the shipped rule)" in r.stdout
    r = emcluster("analyse", "grid-ties", str(run), timeout=300)
    assert r.returncode == 0, r.stderr
    assert "each of their checkpoints (6 E-steps)" in r.stdout and "E-steps with a task below 95% of optimal" in r.stdout
    # the tasks below 95% are judged on their assigned policy's return (every pair is in returns.parquet)
    ts = make_task_set(cfg.tasks)
    chosen = pq.read_table(run / "metrics" / "assignments.parquet").to_pydict()
    low = {it: [] for it in range(1, 7)}
    for it, task, policy in zip(chosen["iteration"], chosen["task"], chosen["policy"]):
        if it in low and by_iteration[it][(task, policy)] < 0.95 * ts.optimal_return(names.index(task)):
            low[it].append(task)
    assert f"tasks below 95%: {sum(map(len, low.values())):,};" in r.stdout
    share = sum(not low[it] for it in (3, 4, 5, 6)) / 4
    r = emcluster("analyse", "seeds", str(run), "--last", "4", timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads((run / "summary.json").read_text())
    final = [f"{t} " for t in names if t in low.get(6, [])]
    (row,) = [line for line in r.stdout.splitlines() if line.startswith("em ") and " 0 " in line[:20]]
    assert f"{summary['mean_return']:8.3f} {summary['held_out_mean']:8.3f}" in row
    out = r.stdout.splitlines()
    group = out[next(i for i, line in enumerate(out) if line.split()[1:2] == ["exact"]) + 1]
    assert group.split()[-2:] == [f"{summary['eval_steps']:,}", f"{100 * summary['eval_saved_share']:.1f}%"]
    (below,) = [line for line in r.stdout.splitlines() if line.startswith("  em-seed0")]
    assert below.endswith(f"[{100 * share:.0f}% of the last 4]") and all(t in below for t in final)
    assert ("  -  [" in below) == (not final)
    # curves: each E-step's mean over tasks of the assigned policy's return, every 4th and the last
    r = emcluster("analyse", "curves", str(run), "--every", "4", timeout=300)
    assert r.returncode == 0, r.stderr
    rows = [line.split() for line in r.stdout.splitlines()[3:]]
    assert [int(x[0]) for x in rows] == [0, 4, 6]
    for x in rows:
        it = int(x[0])
        mine = [by_iteration[it][(t, p)] for it_, t, p in zip(chosen["iteration"], chosen["task"], chosen["policy"])
                if it_ == it]
        assert float(x[2]) == pytest.approx(np.mean(mine), abs=5e-3)
    # curves --by-task: a row per task, each cell the assigned policy's return and (one seed) that policy
    r = emcluster("analyse", "curves", str(run), "--every", "4", "--by-task", timeout=300)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert lines[2].split()[1:] == ["0", "4", "6"] and lines[3].split()[2:] == [x[1] for x in rows]
    by_task = {x.split()[0]: x.split()[1:] for x in lines[4:]}
    assert sorted(by_task) == sorted(names)
    for it_, task, policy in zip(chosen["iteration"], chosen["task"], chosen["policy"]):
        if it_ in (0, 4, 6):
            cell = (0, 4, 6).index(it_)
            ret, pol = by_task[task][2 * cell: 2 * cell + 2]
            assert pol == f"p{policy}" and float(ret) == pytest.approx(by_iteration[it_][(task, policy)], abs=0.05)
    bad = emcluster("analyse", "racing", str(tmp_path / "nothing"), timeout=60)
    assert bad.returncode == 2 and "not a run directory" in bad.stderr and "Traceback" not in bad.stderr


def test_a_greedy_path_that_bumps_a_wall_and_misses_its_goal():
    from emcluster_dist.analyse import greedy_path
    from emcluster_dist.tasks import make_task_set
    from emcluster_dist.tasks.corner_grid import MOVES

    ts = make_task_set(C.load(CONFIGS / "corner_grid.yaml").tasks)
    env = ts.make_env(0, "eval")                         # goal (0, 0) from the centre (3, 3), 7 steps
    left, up = MOVES.index((-1, 0)), MOVES.index((0, -1))
    cells = [(c % env.size, c // env.size) for c in range(env.size ** 2)]
    q = np.zeros((env.size ** 2, 4))
    for c, (x, y) in enumerate(cells):
        q[c, left if x > 0 else up] = 1.0                # left to the edge, then up to the corner
    assert greedy_path(q, env) == (False, True)
    q[:, left] = 2.0                                     # left into the wall at x = 0, and stay there
    assert greedy_path(q, env) == (True, False)
