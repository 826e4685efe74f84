from __future__ import annotations

import contextlib
import copy
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

# One OpenBLAS thread in the test process, as Ray gives its actors (OMP_NUM_THREADS): the numpy
# Atari pipeline's small matmuls gain nothing from threads, and spinning BLAS threads on a loaded
# 2-core machine made them 10-400x slower (measured).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
# What runtime/cluster.connect sets for a run's local Ray, for the tests' own (ray_local, Cluster): no
# idle workers prestarted (runs make actors only).
os.environ.setdefault("RAY_prestart_worker_first_driver", "0")

import numpy as np
import pytest

from emcluster_dist import config as config_mod
from emcluster_dist.driver import Driver
from emcluster_dist.em import policies_of
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"

# Every wall-clock deadline of the suite is a figure measured on an idle 2-core machine times this one
# factor: a slower or shared machine sets EMCLUSTER_TEST_DEADLINES=2 (or more) instead of each test's
# literal growing by itself. A deadline is a bound on a hang, not a speed test (those are benches).
DEADLINE_SCALE = float(os.environ.get("EMCLUSTER_TEST_DEADLINES", "1"))


def deadline_s(seconds: float) -> float:
    """A test's deadline of `seconds` (as measured on an idle 2-core machine), scaled by DEADLINE_SCALE."""
    return seconds * DEADLINE_SCALE


class RecordingObserver:
    """Keeps what the driver reports, writes nothing."""

    def __init__(self):
        self.e_steps, self.m_steps, self.checkpoints, self.summary = [], [], [], None
        self.saved = {}
        self.weights = []
        self.records = []
        self.costs = []
        self.splits = []

    def e_step(self, iteration, loop, returns, assignment, wall_s, cost):
        self.e_steps.append((iteration, loop.env_steps, returns.copy(), assignment.copy()))
        self.costs.append(cost)

    def record(self, iteration, loop, key, value):
        self.records.append((iteration, key, np.array(value, copy=True)))
        if key == "em/weight":
            self.weights.append((iteration, np.array(value, copy=True)))

    def split(self, iteration, loop, event):
        self.splits.append(event)

    def m_step(self, iteration, loop, results, wall_s):
        self.m_steps.append((iteration, results))

    def checkpoint(self, loop, states):
        self.checkpoints.append(loop.iteration)
        self.saved[loop.iteration] = (copy.deepcopy(loop), copy.deepcopy(states))

    def finish(self, summary):
        self.summary = summary


def resume_inline(cfg, names, full, iteration, n_policies):
    """Resume `cfg` in-process from the state `full` (a RecordingObserver) checkpointed at `iteration`:
    (summary, observer) of the resumed run."""
    loop, states = full.saved[iteration]
    workers = InlineWorkers(cfg, n_policies)
    workers.set_states(states)
    part = RecordingObserver()
    return Driver(cfg, names, workers, part).run(loop), part


def run_inline(path, *overrides):
    """A whole run in-process: (summary, observer, task_set, workers)."""
    cfg = config_mod.load(path, list(overrides))
    task_set = make_task_set(cfg.tasks)
    workers = InlineWorkers(cfg, policies_of(cfg.em, len(task_set.names)))
    observer = RecordingObserver()
    summary = Driver(cfg, task_set.names, workers, observer).run()
    return summary, observer, task_set, workers


def _summary_of(args) -> dict:
    return run_inline(*args)[0]


_INLINE: dict[tuple, RecordingObserver] = {}


def inline_baseline(path, *overrides) -> RecordingObserver:
    """What an in-process run of `path` with `overrides` reported (a RecordingObserver), run once per
    test process and kept: the baselines the Ray runs are compared with. Read it, do not change it."""
    key = (str(path), *overrides)
    if key not in _INLINE:
        _INLINE[key] = run_inline(path, *overrides)[1]
    return _INLINE[key]


def run_inline_many(runs: list[tuple]) -> list[dict]:
    """The summaries of several in-process runs, each `(path, *overrides)`, two at a time in fresh
    processes: an in-process run uses one core, and these machines have two."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
        return list(pool.map(_summary_of, runs))


def _once(cls, method: str, when, marker: Path, act, prefix: str):
    """A subclass of the worker class `cls` that runs `act()` inside a call of `method`: the first call,
    in any process, for which `when(self, calls, args)` is true (`calls`: this instance's calls of
    `method` so far, this one included). The marker file, claimed atomically, lets exactly one
    instance act, so the replacement the runtime makes from the same class lives on. Ray ships the
    class by value to its workers; `when` must be a closure or a lambda for that too (a test module
    is not importable there)."""
    def wrapped(self, *args, **kwargs):
        self._once_calls = getattr(self, "_once_calls", 0) + 1
        if when(self, self._once_calls, args):
            try:
                os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                pass
            else:
                act()
        return getattr(cls, method)(self, *args, **kwargs)

    return type(f"{prefix}{cls.__name__}", (cls,), {method: wrapped})


def dies_once(cls, method: str, when, marker: Path):
    """_once whose chosen call kills its process (os._exit, as a crash)."""
    return _once(cls, method, when, marker, lambda: os._exit(1), "Dying")


def hangs_once(cls, method: str, when, marker: Path):
    """_once whose chosen call hangs (sleeps an hour, the process alive) instead of dying."""
    import time

    return _once(cls, method, when, marker, lambda: time.sleep(3600), "Hanging")


def dying(monkeypatch, actor: str, cls, method: str, when, marker: Path) -> None:
    """Make the runtime build its `actor` class (e.g. "EvaluatorActor") from dies_once(cls, ...) from now on."""
    import ray

    from emcluster_dist.runtime import ray_workers as rw

    monkeypatch.setattr(rw, actor, ray.remote(dies_once(cls, method, when, marker)))


def ray_workers(cfg, n_policies, run_dir=None):
    """RayWorkers sized to the connected cluster, with replay segments (replay.persist, on by default
    wherever there is a replay actor) under `run_dir`, or a temporary directory removed at exit."""
    import atexit
    import shutil
    import tempfile

    from emcluster_dist.observe.replay_segments import segment_files_in
    from emcluster_dist.runtime.ray_workers import RayWorkers

    if run_dir is None and cfg.replay.persist:
        run_dir = tempfile.mkdtemp(prefix="emcluster-test-replay-")
        atexit.register(shutil.rmtree, run_dir, True)
    return RayWorkers.start(cfg, n_policies, replay_segments=segment_files_in(run_dir) if run_dir else None)


def run_on_ray(cfg, n_policies):
    """A whole run on the connected Ray cluster: (summary, observer)."""
    workers = ray_workers(cfg, n_policies)
    try:
        observer = RecordingObserver()
        summary = Driver(cfg, make_task_set(cfg.tasks).names, workers, observer).run()
    finally:
        workers.close()
    return summary, observer


def scored_and_trained(observer):
    """Per E-step the policies a RecordingObserver saw scored, and per M-step the ones trained (sets)."""
    return ([set(np.flatnonzero(~np.isnan(r).all(axis=1))) for _, _, r, _ in observer.e_steps],
            [{r.policy for r in results} for _, results in observer.m_steps])


def assert_same_e_steps(a, b, assignments=True, first=0):
    """Two RecordingObservers saw the same E-steps: iterations, env steps, returns (and assignments);
    with `first`, b's are a's from its E-step `first` on (b resumed there)."""
    for (ia, sa, ra, aa), (ib, sb, rb, ab) in zip(a.e_steps[first:], b.e_steps, strict=True):
        assert (ia, sa) == (ib, sb)
        np.testing.assert_array_equal(ra, rb)
        if assignments:
            np.testing.assert_array_equal(aa, ab)


# A pendulum TD3 run small enough for a test: two lengths, short episodes and M-steps.
PENDULUM = ["tasks.lengths=[0.8,1.2]", "tasks.train_max_steps=100", "em.n_policies=2", "em.steps_per_m_step=300",
            "algorithm.warmup_steps=200", "algorithm.batch_size=32", "em.eval_episodes=1",
            "tasks.eval_max_steps=50", "runtime.evaluators=1"]


def one_error_line(result):
    assert result.returncode == 2, result.stderr
    lines = [l for l in result.stderr.splitlines() if l.strip()]
    assert len(lines) == 1 and lines[0].startswith("emcluster: error: "), result.stderr
    assert "Traceback" not in result.stderr + result.stdout
    # nothing else is said about a refused run (its directory, its sizes), but the progress line of a
    # start that was under way when it was refused
    said = [line for line in result.stdout.splitlines() if line.strip() and not line.startswith("starting Ray: ")]
    assert not said, f"a refusal is one line, but stdout has: {said[-5:]}"
    return lines[0]


class NaNAfter:
    """Wraps an environment: the reward (or the observation) turns NaN at step `at` of each episode."""

    def __init__(self, env, at, what="reward"):
        self.env, self.at, self.what, self.t = env, at, what, 0

    def reset(self, **kw):
        self.t = 0
        return self.env.reset(**kw)

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        self.t += 1
        if self.t == self.at:
            if self.what == "reward":
                r = float("nan")
            else:
                obs = np.full_like(obs, np.inf)
        return obs, r, term, trunc, info


def nan_envs(worker, at, what="reward"):
    """Every environment of `worker` (an Evaluator, Learner or Collector) turns NaN at step `at` of each
    episode: its task set's environments wrapped in NaNAfter, played through a SerialBatchEnv."""
    from emcluster_dist.tasks.batch import SerialBatchEnv

    make = worker.task_set.make_env
    worker.task_set.make_env = lambda task, kind: NaNAfter(make(task, kind), at, what)
    if hasattr(worker, "player"):
        worker.player.env = SerialBatchEnv(worker.task_set, "train", worker.player.env.n)
    else:
        worker.env = SerialBatchEnv(worker.task_set, "eval", worker.env.n)
    return worker


def exported_names() -> set[str]:
    """The series names RayMetrics exports, as scraped: Ray's `ray_` prefix, `_total` on counters."""
    import re

    source = (ROOT / "emcluster_dist" / "runtime" / "metrics.py").read_text()
    gauges = re.findall(r'gauge\("(emcluster_[a-z_]+)"', source)
    counters = re.findall(r'counter\("(emcluster_[a-z_]+)"', source)
    assert len(gauges) >= 10 and len(counters) == 2
    return {f"ray_{g}" for g in gauges} | {f"ray_{c}_total" for c in counters}


def check_env_strictly(env) -> None:
    """gymnasium's env checker with its warnings as failures: it only warns, for example of an
    observation outside the observation space. The one advice left a warning is that Box actions be
    symmetric and normalised, which pendulum's [-2, 2] torque is not, as in gymnasium's Pendulum."""
    import warnings

    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*we recommend using a symmetric and normalized space")
        warnings.filterwarnings("ignore", message="builtin type swig.* has no __module__", category=DeprecationWarning)
        check_env(env, skip_render_check=True)


def optimal(task_set) -> np.ndarray:
    return np.array([task_set.optimal_return(t) for t in range(len(task_set.names))])


@contextlib.contextmanager
def driver(*args):
    """`emcluster ARGS` started in a session of its own (stdout and stderr piped, unbuffered), for a
    test to signal; its whole session is killed on the way out where it is still running."""
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", *map(str, args)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


def read_until(proc, prefix: str, timeout_s: float) -> str:
    """The first stdout line of `proc` that starts with `prefix` (within deadline_s(timeout_s))."""
    deadline, line = time.time() + deadline_s(timeout_s), ""
    while time.time() < deadline and not line.startswith(prefix):
        line = proc.stdout.readline()
        assert line or proc.poll() is None, proc.stderr.read()[-2000:]
    assert line.startswith(prefix), f"no line starting {prefix!r} in {timeout_s} s"
    return line


def sigterm(proc, timeout_s: float) -> tuple[str, float]:
    """SIGTERM to `proc`, then its end: (its stderr, the seconds it took to end)."""
    start = time.time()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=deadline_s(timeout_s))
    return err, time.time() - start


def session_left(proc, timeout_s: float = 20) -> list[int]:
    """The processes of `proc`'s session still there after up to deadline_s(timeout_s) (its local Ray)."""
    from emcluster_dist import procs

    deadline = time.time() + deadline_s(timeout_s)
    while procs.in_session(proc.pid) and time.time() < deadline:
        time.sleep(0.2)
    return procs.in_session(proc.pid)


def emcluster(*args, timeout=300, cwd=ROOT):
    """Run the CLI as a user does, in a subprocess. A unit-tier test may not start one that trains,
    sweeps, soaks or benches (cli(...) runs a refusal in-process)."""
    if _TIER[0] == "unit" and args and str(args[0]) in STARTS_RAY and "--help" not in map(str, args):
        raise UnitTierError(f"a unit-tier test ran `emcluster {args[0]}` in a subprocess: call cli(capfd, ...) "
                            "in-process, or move the test to tests/system or tests/full")
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run([sys.executable, "-m", "emcluster_dist", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=deadline_s(timeout))


def fake_cluster(monkeypatch, *nodes: dict[str, float]) -> None:
    """In-process CLI runs see a Ray cluster of these alive `nodes` (each its CPU, GPU and `memory` in
    bytes, as cluster.node_sizes gives them) without starting one: for refusals that need no more of
    Ray than its node sizes (placement.plan)."""
    from emcluster_dist.runtime import cluster, placement

    monkeypatch.setattr(cluster, "connect", lambda rc: None)
    monkeypatch.setattr(cluster, "shutdown", lambda: None)
    monkeypatch.setattr(placement, "node_sizes", lambda: [dict(n) for n in nodes])


def cli(capfd, *args, cwd=None) -> subprocess.CompletedProcess:
    """The CLI called in-process (`cli.main`), as `emcluster` would run it: its exit code and what it
    printed (the SIGTERM handler it installs is put back afterwards)."""
    import signal

    from emcluster_dist import cli as cli_mod

    handler = signal.getsignal(signal.SIGTERM)
    before = os.getcwd()
    capfd.readouterr()
    try:
        if cwd is not None:
            os.chdir(cwd)
        try:
            code = cli_mod.main([str(a) for a in args])
        except SystemExit as e:          # argparse's usage errors
            code = e.code if isinstance(e.code, int) else 2
    finally:
        os.chdir(before)
        signal.signal(signal.SIGTERM, handler)
    out, err = capfd.readouterr()
    return subprocess.CompletedProcess(["emcluster", *map(str, args)], code, out, err)


# The tiers, by the folder a test lives in (docs: README "Tests"). `make test` (the gate) runs
# unit/, ray/ and system/; `make test-full` runs the gate, then full/. The folder sets the marks, so
# a new test cannot drift into the wrong tier: tests/unit/test_layout.py holds the rest (a unit test
# starts no Ray and no training subprocess; every module lives in a tier).
TIERS: dict[str, tuple[str, ...]] = {
    "unit": (),                     # in-process: no Ray, no `emcluster train|sweep|soak|bench` subprocess
    "ray": ("ray",),                # on the shared local Ray of its xdist worker (ray_local), in-process
    "system": ("ray", "system"),    # end to end, one subprocess run (or a multi-node cluster) per promise
    "full": ("full",),              # the rest: soaks, variants, learning thresholds, real services
}


def tier_of(path) -> str | None:
    """The tier folder `path` (a test module) lives in, or None outside every tier."""
    try:
        part = Path(path).resolve().relative_to(ROOT / "tests").parts[0]
    except (ValueError, IndexError):
        return None
    return part if part in TIERS else None


# module-scoped fixtures that run a whole training: the tests that share one go to one xdist worker
# (`--dist loadgroup`), or each worker that steals one of them would run it again
PINNED = {"undisturbed", "short_run", "grid_pool"}


def pytest_collection_modifyitems(config, items):
    """Marks that stay true by themselves: each test takes its tier's marks (TIERS), every test on the
    shared local Ray is `ray`, the tests of a PINNED fixture share an xdist_group, and `gpu` tests are
    skipped where torch sees no CUDA device. Then the order: longest first."""
    cuda = None
    for item in items:
        tier = tier_of(item.path)
        for mark in TIERS.get(tier, ()):
            item.add_marker(mark)
        if "ray_local" in item.fixturenames:
            item.add_marker(pytest.mark.ray)
        for fixture in PINNED & set(item.fixturenames):      # a module fixture is made once: its tests on one worker
            item.add_marker(pytest.mark.xdist_group(f"{item.path.stem}:{fixture}"))
        if item.get_closest_marker("gpu"):
            if cuda is None:
                import torch

                cuda = torch.cuda.is_available()
            if not cuda:
                item.add_marker(pytest.mark.skip(reason="needs a CUDA device (torch.cuda.is_available() is False)"))
    longest_first(items)


def longest_first(items) -> None:
    """Order the tests longest first by tests/durations.json (a test it lacks counts 2 s), the tests of
    one xdist_group together: pytest-xdist hands them out in this order, so the two workers end
    together instead of one finishing a long test alone. The same order on every worker (one file)."""
    import json

    if not DURATIONS.exists():
        return
    seconds = json.loads(DURATIONS.read_text())
    groups: dict[str, list] = {}
    for item in items:
        mark = item.get_closest_marker("xdist_group")
        groups.setdefault(mark.args[0] if mark else item.nodeid, []).append(item)
    cost = {key: sum(seconds.get(i.nodeid, 2.0) for i in members) for key, members in groups.items()}
    items[:] = [i for key in sorted(groups, key=lambda k: -cost[k]) for i in groups[key]]


# The tier of the test now running (set by _tier_guard), for the helpers below.
_TIER: list[str | None] = [None]
STARTS_RAY = ("train", "sweep", "soak", "bench")


class UnitTierError(AssertionError):
    pass


@pytest.fixture(autouse=True)
def _tier_guard(request, monkeypatch):
    """In the unit tier, starting Ray fails the test at once, naming the tier it belongs in; and a unit
    test neither sees nor stops the shared local Ray (ray_local) that a Ray-tier test run earlier on
    the same xdist worker left up (an in-process CLI refusal calls cluster.shutdown on its way out)."""
    tier = tier_of(request.node.path)
    _TIER[0] = tier
    if tier == "unit":
        import ray

        def refuse(*args, **kwargs):
            raise UnitTierError("a unit-tier test started Ray (ray.init): it belongs in tests/ray, tests/system "
                                "or tests/full (tests/conftest.py TIERS)")

        monkeypatch.setattr(ray, "init", refuse)
        monkeypatch.setattr(ray, "is_initialized", lambda: False)
        monkeypatch.setattr(ray, "shutdown", lambda *args, **kwargs: None)
    yield
    _TIER[0] = None


@pytest.fixture(scope="session")
def ray_local():
    """One real 2-CPU local Ray instance shared by the in-process Ray tests (one per pytest-xdist
    worker). A start that fails (Ray's node start-up has a deadline, which a loaded 2-core machine
    starting two instances at once can miss) is tried once more."""
    import ray

    for attempt in range(2):
        try:
            ray.init(address="local", num_cpus=2, include_dashboard=False, logging_level="WARNING")
            break
        except Exception:  # Ray raises a bare Exception when its node does not start in time  # noqa: BLE001
            ray.shutdown()
            if attempt:
                raise
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def undisturbed(ray_local, tmp_path_factory):
    """replay_faults.train_pendulum of TWO_M_STEPS with nothing failing: what every disturbed run of it must
    equal (run once per module; its tests share one xdist worker, PINNED)."""
    from replay_faults import TWO_M_STEPS, train_pendulum

    return train_pendulum(config_mod.load(CONFIGS / "pendulum.yaml", TWO_M_STEPS), tmp_path_factory.mktemp("undisturbed"))


def smoke_run(config: str, run_dir: Path, steps: int = 600, *sets: str):
    """One iteration (E-step, M-step, final E-step) of a shipped smoke config on a local 2-CPU Ray, with
    M-steps of `steps` (past its min_replay of 500, so each collector feeds its frame replay and each
    learner updates) and any further `sets` (KEY=VALUE): (the CLI's output, the summary, the
    TensorBoard events)."""
    import json

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = emcluster("train", CONFIGS / config, "--set", "runtime.num_cpus=2", "--set", "em.iterations=1",
                    "--set", f"em.steps_per_m_step={steps}", *(a for kv in sets for a in ("--set", kv)),
                    "--run-dir", run_dir, timeout=400)
    assert out.returncode == 0, out.stderr[-3000:]
    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    for p in range(2):      # the M-step really learned: each policy's learner updated, each collector filled its replay
        (updates,) = [e.value for e in acc.Scalars(f"train/policy_{p}/updates")]
        (frames,) = [e.value for e in acc.Scalars(f"train/policy_{p}/replay_size")]
        assert frames >= steps, (p, frames)                    # a frame per step played, one more per episode
        assert updates >= (steps - 500) // 4, (p, updates)     # one per 4 steps past min_replay
    return out, json.loads((run_dir / "summary.json").read_text()), acc


def scalar_steps(run_dir, tag):
    """(step, value) of every TensorBoard scalar `tag` a run directory holds."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir / "tb"), size_guidance={"scalars": 0})
    acc.Reload()
    return [(e.step, e.value) for e in acc.Scalars(tag)]


def kill_9_and_resume(tmp_path, config, args, kill_after, straight_in_process=False):
    """`emcluster train config args` killed with SIGKILL once it has `kill_after` checkpoints, then
    resumed, ends with the uninterrupted run's assignments, returns, summary and TensorBoard steps.
    The uninterrupted run is a second `emcluster train`, or with `straight_in_process` the same run
    in this process (runner.train on InlineWorkers, which play what the Ray actors play: tests/ray/
    test_ray.py), writing the same run directory without a second local Ray. Returns the resumed
    run's summary."""
    import json
    import signal
    import time

    import pyarrow.parquet as pq

    # The uninterrupted run and the run to be killed start together: most of a short run is Ray's
    # start-up, which overlaps.
    straight, whole = tmp_path / "straight", None
    if not straight_in_process:
        whole = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(config), *args,
                                  "--run-dir", str(straight)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True)
    run_dir = tmp_path / "killed"
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "train", str(config), *args,
                             "--run-dir", str(run_dir)], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    if straight_in_process:
        import io

        from emcluster_dist.runner import load_config, train

        sets = [a.removeprefix("--set=") for a in args if a != "--set"]
        cfg, task_set = load_config(str(config), sets)
        train(cfg, task_set, straight, False, io.StringIO(),
              workers=InlineWorkers(cfg, policies_of(cfg.em, len(task_set.names))))
    deadline = time.time() + deadline_s(240)
    while time.time() < deadline:
        done = list((run_dir / "checkpoints").glob("iter_*")) if (run_dir / "checkpoints").exists() else []
        if len(done) >= kill_after:
            break
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(done) >= kill_after, f"the run wrote {len(done)} checkpoints in {deadline_s(240):.0f} s"
    assert not (run_dir / "summary.json").exists()
    if whole is not None:
        _, err = whole.communicate(timeout=deadline_s(300))
        assert whole.returncode == 0, err[-3000:]
    out = emcluster("train", config, *args, "--run-dir", run_dir, "--resume")
    assert out.returncode == 0, out.stderr[-3000:]
    assert "resuming" in out.stdout

    a = pq.read_table(straight / "metrics" / "assignments.parquet").to_pydict()
    b = pq.read_table(run_dir / "metrics" / "assignments.parquet").to_pydict()
    assert a == b                                   # same seed: same assignments, every iteration once
    ra = pq.read_table(straight / "metrics" / "returns.parquet").to_pydict()
    rb = pq.read_table(run_dir / "metrics" / "returns.parquet").to_pydict()
    assert ra == rb
    # a growing run's tree (em.n_policies grow): every split and judgement once, with the same evidence
    assert (straight / "metrics" / "splits.parquet").exists() == (run_dir / "metrics" / "splits.parquet").exists()
    if (straight / "metrics" / "splits.parquet").exists():
        assert pq.read_table(straight / "metrics" / "splits.parquet").to_pydict() == \
            pq.read_table(run_dir / "metrics" / "splits.parquet").to_pydict()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (straight, run_dir))
    assert (sa["assignment"], sa["returns"], sa["env_steps"], sa["eval_steps"]) == \
           (sb["assignment"], sb["returns"], sb["env_steps"], sb["eval_steps"])
    # and each says how it was made: one uninterrupted, the other resumed exactly, once
    assert sa["exact"] and sa["resumes"] == [] and sb["exact"] and not sb["warmed_again"]
    assert [r["exact"] for r in sb["resumes"]] == [True] and sb["resumes"][0]["iteration"] >= kill_after
    # and each replay ends with the same rows: the rows the killed run wrote past its checkpoint were
    # dropped on resume and played again (an off-policy run's replay on disk; tabular Q has none)
    from emcluster_dist.observe.checkpoints import CheckpointStore

    ca, cb = (CheckpointStore(d / "checkpoints").latest() for d in (straight, run_dir))
    assert [s.counters.get("replay_rows") for s in ca.states] == [s.counters.get("replay_rows") for s in cb.states]
    steps_a, steps_b = scalar_steps(straight, "eval/mean_return"), scalar_steps(run_dir, "eval/mean_return")
    assert [s for s, _ in steps_b] == [s for s, _ in steps_a]      # no duplicate, none missing
    np.testing.assert_allclose([v for _, v in steps_b], [v for _, v in steps_a])
    return sb


def stop_a_sweep(tmp_path, sig, code: int) -> None:
    """`emcluster sweep` of two grid runs sent `sig` once both have a checkpoint: it exits `code` within
    seconds, saying why, and each run keeps its checkpoints (no temporary ones, no traceback)."""
    import signal
    import time

    def as_at_a_terminal():
        # A shell's background job (`make test &`, as a CI script may start the suite) ignores SIGINT, and
        # a Python started with SIGINT ignored installs no KeyboardInterrupt for it: the sweep would not
        # see the Ctrl-C that this test stands for.
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    out = tmp_path / sig.name
    proc = subprocess.Popen([sys.executable, "-m", "emcluster_dist", "sweep", "corner_grid", "--seeds", "2",
                             "--strategies", "em", "--set", "em.iterations=2000", "--set", "runtime.evaluators=1",
                             "--set", "runtime.num_cpus=2", "--out", str(out)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=as_at_a_terminal)
    deadline = time.monotonic() + deadline_s(120)
    while time.monotonic() < deadline and not all(list((out / f"em-seed{k}" / "checkpoints").glob("iter_*"))
                                                   for k in (0, 1)):
        time.sleep(0.1)
    sent = time.monotonic()
    proc.send_signal(sig)
    try:
        _, err = proc.communicate(timeout=deadline_s(120))
    except subprocess.TimeoutExpired:
        # not left running past the test (2,000 iterations): SIGTERM takes its local Ray with it
        proc.send_signal(signal.SIGTERM)
        try:
            _, err = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
        pytest.fail(f"{sig.name}: no exit within {deadline_s(120):.0f} s; {err[-2000:]}")
    took = time.monotonic() - sent
    assert proc.returncode == code, err[-2000:]
    # docs/fault-tolerance.md: the runs are ended at once, then at most 30 s for their threads (a
    # loaded 2-core machine has taken 20.3 s)
    assert took < deadline_s(40), f"{sig.name}: {took:.1f} s to stop"
    assert "interrupted" in err or "SIGTERM" in err
    for k in (0, 1):
        checkpoints = out / f"em-seed{k}" / "checkpoints"
        assert list(checkpoints.glob("iter_*")) and not list(checkpoints.glob(".tmp-*"))
    assert "Traceback" not in err, err[-2000:]


class Watched:
    """Workers that pass every call on and note each train call's plan and each call's interval."""

    def __init__(self, workers):
        self.workers = workers
        self.plans, self.intervals, self.snapshots = [], [], 0

    def __getattr__(self, name):
        return getattr(self.workers, name)

    def _timed(self, kind, iteration, call):
        start = time.perf_counter()
        out = call()
        self.intervals.append((kind, iteration, start, time.perf_counter()))
        return out

    def evaluate(self, iteration, pairs, request=None, snapshot=None):
        return self._timed("e", iteration, lambda: self.workers.evaluate(iteration, pairs, request, snapshot))

    def train(self, iteration, plan, policies=None):
        self.plans.append((iteration, np.array(plan.assignment), None if policies is None else list(policies)))
        return self._timed("m", iteration, lambda: self.workers.train(iteration, plan, policies))

    def snapshot(self):
        self.snapshots += 1
        return self.workers.snapshot()


def lock_hashes(text: str) -> dict[str, list[str]]:
    """{name: its --hash values} of a hashed lock (requirements/verify.py reads the pins)."""
    import verify

    out, name = {}, None
    for line in text.splitlines():
        m = verify._PIN.match(line.strip())
        if m:
            name = verify.canonical(m.group(1))
            out[name] = []
        elif name and line.strip().startswith("--hash=sha256:"):
            out[name].append(line.strip().removeprefix("--hash=sha256:").rstrip(" \\"))
        elif not line.startswith(" "):
            name = None
    return out


def mounted_prometheus_config(tmp_path: Path, token_file: Path) -> Path:
    """deploy/prometheus/prometheus.yml with the paths docker-compose.yml mounts pointed at files here."""
    text = (ROOT / "deploy" / "prometheus" / "prometheus.yml").read_text()
    shutil.copy(ROOT / "deploy" / "prometheus" / "rules.yml", tmp_path / "rules.yml")
    text = text.replace("/etc/prometheus/rules.yml", str(tmp_path / "rules.yml"))
    text = text.replace("/run/secrets/ray_token", str(token_file))
    out = tmp_path / "prometheus.yml"
    out.write_text(text)
    return out


# ------------------------------------------------------------------ durations
# `pytest --record-durations` keeps each test's seconds (setup, call and teardown together) in
# tests/durations.json, merged into what is there: the figures `make test-durations` sums per tier
# (tests/tools/durations.py). Recorded from clean runs of both tiers; README "Tests" says when.
DURATIONS = ROOT / "tests" / "durations.json"
_durations: dict[str, float] = {}


def pytest_addoption(parser):
    parser.addoption("--record-durations", action="store_true",
                     help=f"merge each test's seconds into {DURATIONS.relative_to(ROOT)}")


def pytest_runtest_logreport(report):
    _durations[report.nodeid] = _durations.get(report.nodeid, 0.0) + report.duration


def pytest_sessionfinish(session, exitstatus):
    import json

    config = session.config
    if not config.getoption("--record-durations") or hasattr(config, "workerinput"):   # xdist's controller writes
        return
    kept = json.loads(DURATIONS.read_text()) if DURATIONS.exists() else {}
    kept.update({k: round(v, 2) for k, v in _durations.items()})
    DURATIONS.write_text(json.dumps(dict(sorted(kept.items())), indent=0) + "\n")
