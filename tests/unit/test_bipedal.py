"""BipedalWalker task sets: gymnasium's env checker, each reward and ending on scripted actions,
the body and the stumps as configured, rendering, and a smoke EM run with TD3 on each set."""

import numpy as np
import pytest
from gymnasium.envs.box2d import bipedal_walker as bw

from emcluster_dist import config as C
from emcluster_dist.tasks import make_task_set
from emcluster_dist.tasks.bipedal import COURSE_END, START_X, WalkerEnv

from conftest import CONFIGS, check_env_strictly, run_inline


HOP = [([0, 1, 1, 0], 12), ([0, -1, -1, -1], 7), ([0, 0, 0, 0], 60)]    # a crouch, a push, then still


def task_set(kind, **tasks):
    return make_task_set(C.from_dict({"tasks": {"kind": kind, **tasks}, "algorithm": {"kind": "td3"}}).tasks)


def walker(reward="run", leg=45.0, stumps=(), finish=COURSE_END, energy=3.5e-4, fall=100.0, **kw):
    return WalkerEnv(reward, leg, list(stumps), finish, energy, fall, 2000, **kw)


def play(env, script, seed=0):
    """Steps of `script` [(action, repeats)], each with the hull position and foot contact after it."""
    env.reset(seed=seed)
    out = []
    for action, repeats in script:
        for _ in range(repeats):
            a = np.array(action, np.float32)
            obs, r, term, trunc, info = env.step(a)
            out.append(dict(a=a, r=r, term=term, info=info, x=float(env.hull.position.x),
                            y=float(env.hull.position.y), vx=float(env.hull.linearVelocity.x),
                            ground=bool(env.legs[1].ground_contact or env.legs[3].ground_contact)))
            if term or trunc:
                return out
    return out


def energy(a, c=3.5e-4):
    return c * 80 * float(np.abs(a).sum())


@pytest.mark.parametrize("kind", ["bipedal_track", "bipedal_legs"])
def test_every_task_passes_gymnasiums_env_checker(kind):
    ts = task_set(kind)
    assert len(ts.names) == {"bipedal_track": 6, "bipedal_legs": 9}[kind]
    for t in range(len(ts.names)):
        check_env_strictly(ts.make_env(t, "train"))
    assert ts.observation_space.shape == (24,) and ts.action_space.shape == (4,)


def test_a_jump_earns_its_landing_reward_as_the_task_defines_it():
    for kind in ("high_jump", "long_jump"):
        steps = play(walker(kind), HOP)
        # replay the hull's path: the first contact after both feet were off the ground is a landing,
        # paid on that step; every step pays the energy cost
        grounded, flying, contact_x, takeoff_y, peak, landings = False, False, 0.0, 0.0, 0.0, []
        for s in steps:
            pay = 0.0
            if s["ground"]:
                if flying:
                    pay = (peak - takeoff_y) - abs(s["x"] - START_X) if kind == "high_jump" else s["x"] - contact_x
                    landings.append(pay)
                    assert s["info"]["landing"] == pytest.approx(pay, abs=1e-6)
                grounded, flying, contact_x, takeoff_y = True, False, s["x"], s["y"]
            elif grounded:
                peak = max(peak, s["y"]) if flying else s["y"]
                flying = True
            assert s["r"] == pytest.approx(pay - energy(s["a"]), abs=1e-6)
        assert landings, f"{kind}: the scripted hop never left the ground"
        assert not any(s["term"] for s in steps)
        if kind == "high_jump":
            assert max(landings) > 0                            # this hop gains more height than it drifts


def test_a_fall_gives_the_penalty_and_ends_the_episode():
    for fall in (100.0, 30.0):
        steps = play(walker("run", fall=fall), [([-1, 1, -1, 1], 500)])
        assert steps[-1]["term"] and steps[-1]["info"]["fell"] and steps[-1]["r"] == -fall
        assert len(steps) < 500 and not any(s["term"] for s in steps[:-1])


def test_the_finish_line_ends_a_run_and_the_run_pays_for_speed():
    env = walker("run", finish=START_X + 3.0)
    controller = bw.BipedalWalkerHeuristics()                   # gymnasium's scripted walking gait
    obs, _ = env.reset(seed=0)
    for t in range(2000):
        a = np.asarray(controller.step_heuristic(obs), np.float32)
        obs, r, term, trunc, info = env.step(a)
        assert r == pytest.approx(0.1 * env.hull.linearVelocity.x - energy(np.clip(a, -1, 1)), abs=1e-5)
        if term:
            break
    assert info.get("finished") and env.hull.position.x > START_X + 3.0 and not info.get("fell")
    sprint = task_set("bipedal_track", sprint_finish=12.5)
    assert sprint.spec(sprint.names.index("sprint"))["finish_x"] == 12.5


def test_the_leg_length_changes_the_body():
    heights = {}
    for leg in (25.0, 45.0):
        env = walker("standard", leg=leg)
        env.reset(seed=0)
        for body in env.legs:                                   # upper and lower segments, both legs
            ys = [v[1] for v in body.fixtures[0].shape.vertices]
            assert max(ys) - min(ys) == pytest.approx(leg / 30.0, rel=1e-6)
        heights[leg] = env.hull.position.y
    assert heights[45.0] > heights[25.0] + 0.9                  # the longer legs hold the hull higher
    assert bw.LEG_H == pytest.approx(34 / 30)                   # gymnasium's own walker is left as it was
    stock = bw.BipedalWalker()
    stock.reset(seed=0)
    ys = [v[1] for v in stock.legs[0].fixtures[0].shape.vertices]
    assert max(ys) - min(ys) == pytest.approx(34 / 30, rel=1e-6)


def stump_boxes(env):
    boxes = []
    for body in env.terrain:
        v = body.fixtures[0].shape.vertices
        if len(v) == 4:
            xs, ys = [p[0] for p in v], [p[1] for p in v]
            boxes.append((min(xs), max(xs) - min(xs), max(ys) - min(ys)))     # Box2D keeps float32
    return sorted(boxes)


def test_obstacles_are_where_the_config_puts_them_and_the_lidar_sees_them():
    legs = task_set("bipedal_legs", obstacle_height=0.3, first_obstacle=8.0)
    width = 14 / 30
    for name, gap in (("legs25_flat", 0), ("legs25_every2m", 2.0), ("legs45_every4m", 4.0)):
        env = legs.make_env(legs.names.index(name), "eval")
        env.reset(seed=0)
        boxes = stump_boxes(env)
        if gap == 0:
            assert boxes == []                                  # flat means flat: no bumps
            continue
        xs = [b[0] for b in boxes]
        assert xs[0] == pytest.approx(8.0, abs=1e-4) and all(b[2] == pytest.approx(0.3, abs=1e-4) for b in boxes)
        assert np.allclose(np.diff(xs), width + gap, atol=1e-3) and xs[-1] + width < COURSE_END
    track = task_set("bipedal_track")
    hurdles = track.make_env(track.names.index("hurdles"), "eval")
    hurdles.reset(seed=0)
    boxes = stump_boxes(hurdles)
    assert boxes[0][0] == pytest.approx(20 * 14 / 30, abs=1e-4) and all(b[2] == pytest.approx(1.0, abs=1e-4) for b in boxes)
    assert np.allclose(np.diff([b[0] for b in boxes]), width + 4.0, atol=1e-3)
    for t in range(len(track.names)):
        if track.names[t] != "hurdles":
            e = track.make_env(t, "eval")
            e.reset(seed=0)
            assert stump_boxes(e) == []
    near, flat = walker(stumps=[(START_X + 1.0, width, 1.0)]), walker()
    lidar_near, lidar_flat = near.reset(seed=0)[0][14:], flat.reset(seed=0)[0][14:]
    assert (lidar_near < lidar_flat - 0.05).any()               # a stump ahead shortens some lidar rays


def test_rgb_array_rendering_shows_the_terrain_and_the_walker():
    ts = task_set("bipedal_legs")
    env = ts.make_env(ts.names.index("legs35_every2m"), "eval", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5     # sky, ground, stumps, hull, legs
    env.close()


def test_bad_walker_configs_name_the_key():
    with pytest.raises(C.ConfigError, match="tasks.tasks: unknown event 'pole_vault'"):
        task_set("bipedal_track", tasks=["sprint", "pole_vault"])
    with pytest.raises(C.ConfigError, match=r"tasks.tasks\[1\]: .sprint. repeats tasks.tasks\[0\]"):
        task_set("bipedal_track", tasks=["sprint", "sprint"])
    with pytest.raises(C.ConfigError, match="tasks.leg_lengths: must be > 0"):
        task_set("bipedal_legs", leg_lengths=[0.0])


@pytest.mark.parametrize("config", ["bipedal_track.yaml", "bipedal_legs.yaml"])
def test_a_smoke_em_run_with_td3_on_each_walker_set(config):
    summary, observer, task_set_, _ = run_inline(
        CONFIGS / config, "em.n_policies=2", "em.iterations=1", "em.steps_per_m_step=300", "em.eval_episodes=1",
        "tasks.train_max_steps=100", "tasks.eval_max_steps=60", "algorithm.warmup_steps=150",
        "algorithm.batch_size=32", "algorithm.hidden=[32,32]")
    assert summary["env_steps"] >= 2 * 300 and len(summary["returns"]) == len(task_set_.names)
    assert all(np.isfinite(summary["returns"]))
    assert all(r.metrics["updates"] > 0 for r in observer.m_steps[0][1])
