"""MinAtar as a task set (tasks/minatar.py): the games through the package's gymnasium environments,
one padded frame per state, IQN's MinAtar torso, the normalised scores, `analyse scores`. The
smoke job on Ray: tests/system/test_minatar_smoke.py."""

import numpy as np
import pytest

from emcluster_dist import config as C
from emcluster_dist.tasks import make_task_set

from conftest import CONFIGS, emcluster


MINATAR = ["tasks.kind=minatar", "algorithm.kind=iqn", "algorithm.torso=minatar"]


def test_the_five_games_keep_their_minimal_action_sets_and_share_one_padded_frame():
    ts = make_task_set(C.load(None, MINATAR).tasks)
    assert ts.names == ("asterix", "breakout", "freeway", "seaquest", "space_invaders")
    assert ts.action_counts == (5, 3, 3, 6, 4) and ts.action_space.n == 6
    assert ts.observation_space.shape == (1, 100, 10)              # Seaquest's 10 channels of 10 x 10
    obs, _ = ts.make_env(1, "train").reset(seed=3)                  # Breakout: 4 channels
    assert obs.dtype == np.uint8 and set(np.unique(obs)) <= {0, 255}
    assert obs[0, 40:].max() == 0 and obs[0, :40].max() == 255     # channels 4..9 are padding
    only = make_task_set(C.load(None, [*MINATAR, "tasks.games=[breakout]"]).tasks)
    assert only.observation_space.shape == (1, 40, 10)


def test_an_episode_is_fixed_by_its_seed_and_cut_at_the_cap():
    ts = make_task_set(C.load(None, [*MINATAR, "tasks.max_episode_steps=30"]).tasks)

    def play(seed):
        env, out = ts.make_env(0, "eval"), []
        obs, _ = env.reset(seed=seed)
        for step in range(40):
            obs, reward, term, trunc, _ = env.step(step % ts.action_counts[0])
            out.append((obs.copy(), reward, term, trunc))
            if term or trunc:
                break
        return out

    a, b, c = play(5), play(5), play(6)
    assert len(a) == len(b) and all((x[0] == y[0]).all() and x[1:] == y[1:] for x, y in zip(a, b))
    assert any((x[0] != y[0]).any() for x, y in zip(a, c))
    assert a[-1][3] or a[-1][2]
    if not a[-1][2]:
        assert len(a) == 30                                         # truncated at the cap, not terminated


def test_bad_minatar_configs_are_refused_naming_the_field():
    with pytest.raises(C.ConfigError, match="tasks.games: unknown MinAtar game 'pong'"):
        C.load(None, [*MINATAR, "tasks.games=[pong]"])
    with pytest.raises(C.ConfigError, match="algorithm.torso: nature does not fit tasks.kind minatar"):
        C.load(None, ["tasks.kind=minatar", "algorithm.kind=iqn"])
    with pytest.raises(C.ConfigError, match="algorithm.torso: minatar does not fit tasks.kind atari"):
        C.load(CONFIGS / "atari_smoke.yaml", ["algorithm.torso=minatar"])


def test_the_minatar_torso_sees_each_channel_as_its_own_plane():
    import torch

    from emcluster_dist.algorithms.iqn import IQNNetwork

    net = IQNNetwork((1, 40, 10), (3,), embed=8, torso="minatar")
    conv = net.torso[2]
    assert isinstance(conv, torch.nn.Conv2d) and conv.in_channels == 4 and conv.out_channels == 16
    frame = torch.zeros(1, 1, 40, 10)
    frame[0, 0, 20 + 4, 5] = 255.0                                  # channel 2, row 4, column 5
    planes = torch.zeros(1, 4, 10, 10)
    planes[0, 2, 4, 5] = 255.0
    with torch.no_grad():
        np.testing.assert_allclose(net.torso(frame), torch.flatten(torch.relu(conv(planes)), 1))
    assert net.fc.out_features == 128


def test_scores_are_normalised_against_random_play_and_the_minatar_papers_dqn():
    from emcluster_dist.tasks.minatar import REFERENCE_SCORES, dqn_normalised
    from emcluster_dist.tasks.scores import normaliser

    random, dqn, _ = REFERENCE_SCORES["breakout"]
    assert dqn_normalised("breakout", random) == 0.0 and dqn_normalised("breakout", dqn) == pytest.approx(1.0)
    assert dqn_normalised("pong", 3.0) is None
    n = normaliser("minatar")
    assert n.tag == "dqnns" and n.score("freeway", 48.0) == pytest.approx(1.0)
    assert normaliser("atari").tag == "hns" and normaliser("corner_grid") is None


def test_analyse_scores_gives_runs_of_other_games_a_table_each_and_counts_over_all(tmp_path):
    """PPT a game at a time (make results-minatar): runs of different task lists, a table per list."""
    import json

    import yaml

    from emcluster_dist import config as C
    from emcluster_dist.tasks.minatar import REFERENCE_SCORES


    runs = []
    for game, held, chosen in (("asterix", 11.0, 12.5), ("breakout", 2.0, 3.0), ("breakout", 9.0, 8.0)):
        run = tmp_path / f"per_task-games_{game}_-seed{len(runs)}"
        run.mkdir()
        cfg = C.load("minatar", [f"tasks.games=[{game}]", "em.strategy=per_task"])
        (run / "config.yaml").write_text(yaml.safe_dump(C.to_dict(cfg)))
        (run / "summary.json").write_text(json.dumps({"tasks": [game], "returns": [chosen],
                                                      "held_out_returns": [held]}))
        runs.append(run)
    out = emcluster("analyse", "scores", *runs, timeout=120)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    headers = [i for i, line in enumerate(lines) if line.startswith("run ")]
    assert len(headers) == 2 and lines[headers[0]].split()[1] == "asterix" and lines[headers[1]].split()[1] == "breakout"
    random, dqn, _ = REFERENCE_SCORES["asterix"]
    assert f"11.00 (12.50) {(11.0 - random) / (dqn - random):.2f}" in lines[headers[0] + 1]
    # each run's count, then how it was made (a record from before the field, its config exact: `config`)
    assert lines[headers[0] + 1].endswith("1 of 1  config") and lines[headers[1] + 1].endswith("0 of 1  config")
    assert lines[-2] == "over the 2 task lists: 2 of 3 (run, task) pairs at >= 0.6"
    assert lines[-1].startswith("made: whole, run uninterrupted; ")


def test_analyse_scores_gives_each_strategy_its_mean_and_iqm_with_stratified_bootstrap_intervals(tmp_path, capsys):
    import json

    import yaml

    from emcluster_dist import cli as cli_mod
    from emcluster_dist import config as C
    from emcluster_dist.observe.aggregate import iqm
    from emcluster_dist.tasks.minatar import REFERENCE_SCORES

    games = ["asterix", "breakout"]
    held = {"em": [[3.0, 4.0], [5.0, 6.0]], "single": [[1.0, 2.0], [2.0, 9.0]], "per_task": [[7.0, 1.0]]}
    runs = []
    for strategy, rows in held.items():
        for seed, returns in enumerate(rows):
            run = tmp_path / f"{strategy}-seed{seed}"
            run.mkdir()
            cfg = C.load("minatar", [f"tasks.games=[{','.join(games)}]", f"em.strategy={strategy}"])
            (run / "config.yaml").write_text(yaml.safe_dump(C.to_dict(cfg)))
            (run / "summary.json").write_text(json.dumps({"tasks": games, "returns": returns, "held_out_returns": returns}))
            runs.append(str(run))
    assert cli_mod.main(["analyse", "scores", *runs]) == 0
    lines = capsys.readouterr().out.splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("held out, DQN-normalised score (MinAtar paper, 1M frames) over runs and tasks"))
    shown = {line.split()[0]: line for line in lines[start + 1:start + 3]}
    assert set(shown) == {"em", "single"}         # PPT's one run of two games is too few to aggregate
    norm = lambda g, r: (r - REFERENCE_SCORES[g][0]) / (REFERENCE_SCORES[g][1] - REFERENCE_SCORES[g][0])  # noqa: E731
    x = np.array([[norm(g, r) for g, r in zip(games, row)] for row in held["single"]])
    assert f"2 runs x 2 tasks   mean {x.mean():.3f} [" in shown["single"] and f"IQM {iqm(x):.3f} [" in shown["single"]


def test_the_figure_6_configs_hold_as_many_trainable_parameters_as_em():
    """Paper A.4 on MinAtar: minatar4 (EM, n = 2) sets the count; minatar4_ppt and minatar4_sp are
    scaled by algorithm.width to the nearest whole channel count, and play the same budget of frames."""
    from emcluster_dist.cli import agent_parameters, load_config, make_algorithm

    totals, loaded = {}, {}
    for name in ("minatar4", "minatar4_ppt", "minatar4_sp"):
        cfg, ts = loaded[name] = load_config(name, [])
        totals[cfg.em.strategy] = agent_parameters(cfg, ts, make_algorithm(cfg.algorithm, ts))
    assert totals == {"em": (2, 401_438), "per_task": (4, 385_611), "single": (1, 400_927)}
    for name, (cfg, ts) in loaded.items():
        assert ts.names == loaded["minatar4"][1].names and cfg.em.held_out_episodes == 10
        frames = cfg.em.iterations * cfg.em.steps_per_m_step * agent_parameters(cfg, ts, make_algorithm(cfg.algorithm, ts))[0]
        assert frames == 1_000_000, name
    # the nearest whole channel count: one more channel would put PPT further off than it is
    wider, _ = load_config("minatar4_ppt", ["algorithm.width=0.657"])
    over = agent_parameters(wider, ts, make_algorithm(wider.algorithm, ts))[1]
    assert abs(over / 401_438 - 1) > abs(385_611 / 401_438 - 1)
