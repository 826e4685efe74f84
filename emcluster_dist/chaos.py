"""`emcluster soak`: the chaos soak. One run undisturbed and the same run disturbed, side by side
(each `emcluster train` in a process of its own, with its own local Ray), and a harness that hurts
the disturbed one as an operator's bad day would, from outside, with nothing in the system's code
to help it:

- **kills**: SIGKILL of an evaluator's, a learner's, a replay actor's or a collector's process,
  chosen while it is busy (its CPU time grows), so that most land inside a call;
- **hangs**: SIGSTOP of one process of each kind (alive, answering nothing), which the run must
  find by its deadlines (`faults.m_step_stall_s`, `faults.eval_timeout_s`) and replace;
- **one SIGTERM of the driver**, which must stop it cleanly (exit 143, no temporary checkpoint
  directory, none of its Ray processes left within a few seconds), followed by `--resume`.

Which fault comes when (the iteration each waits for, the order of the kinds, which of the busy
processes is hit) is drawn from `--seed`. The actor processes are found among the driver's
descendants by the titles Ray gives them (`ray::WatchedLearner` and so on). At the end the
disturbed run's summary and metric tables must equal the undisturbed run's (all but wall time);
the figure printed last says how many faults of each kind were survived and whether they do.
The run is `configs/chaos_soak.yaml` by default: it has replay persistence on and collectors in
fixed order, without which a redone M-step is not identical (docs/fault-tolerance.md).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from emcluster_dist import procs
from emcluster_dist.observe.files import append_log, write_json_atomic

# the titles of the actors' processes (ray::<class name>), per kind of actor
TITLES = {"evaluator": ("Evaluator",), "learner": ("WatchedLearner", "Learner"),
          "replay": ("ReplayServer", "FrameReplayServer"), "collector": ("Collector",)}
KINDS = tuple(TITLES)
# summary keys that may differ between two runs of the same config and seed
UNSTABLE = {"wall_time_s", "resumes"}     # how long it took, and where it was resumed (its `exact` must agree)


# ---------------------------------------------------------------- processes


def kind_of(pid: int) -> str | None:
    name = procs.title(pid)
    if not name.startswith("ray::"):
        return None
    cls = name[5:].split()[0].split(".")[0]
    return next((kind for kind, titles in TITLES.items() if cls in titles), None)


def actors_of(driver: int) -> dict[str, list[int]]:
    """The driver's actor processes by kind, each kind's pids sorted."""
    out: dict[str, list[int]] = {kind: [] for kind in KINDS}
    for pid in procs.descendants(driver):
        kind = kind_of(pid)
        if kind is not None and procs.alive(pid):
            out[kind].append(pid)
    return {kind: sorted(pids) for kind, pids in out.items()}


def busy(pids: list[int], window_s: float = 0.25) -> list[int]:
    """Those of `pids` whose CPU time grew over `window_s`: inside a call."""
    before = {pid: procs.cpu_ticks(pid) for pid in pids}
    time.sleep(window_s)
    return [pid for pid in pids if before[pid] is not None and (procs.cpu_ticks(pid) or 0) > before[pid]]


# ---------------------------------------------------------------- the plan


@dataclass
class Fault:
    at: int                  # the iteration (checkpoints written) it waits for
    what: str                # kill, hang or sigterm
    kind: str = ""           # the actor kind (not for sigterm)
    done: str = ""           # what happened, for the report
    inside: bool = False     # the process was busy (inside a call) when hit
    pid: int = 0


def plan(seed: int, iterations: int, kills: int) -> list[Fault]:
    """`kills` kills spread over the kinds (each at least once), one hang of each kind and one SIGTERM,
    each at its own iteration, drawn from `seed`."""
    rng = np.random.default_rng([seed, 0xC4A05])
    kinds = [KINDS[i % len(KINDS)] for i in range(kills)]
    faults = [Fault(0, "kill", k) for k in kinds] + [Fault(0, "hang", k) for k in KINDS] + [Fault(0, "sigterm")]
    order = rng.permutation(len(faults))
    first, last = 2, iterations - 2               # the first iterations start the run; the last end it
    if last - first < len(faults):
        raise ValueError(f"the soak needs at least {len(faults) + 4} iterations for {len(faults)} faults, "
                         f"the config has {iterations}")
    ats = np.sort(rng.choice(np.arange(first, last), size=len(faults), replace=False))
    out = [faults[i] for i in order]
    for f, at in zip(out, ats):
        f.at = int(at)
    return out


# ---------------------------------------------------------------- the runs


def done_iterations(run_dir: Path) -> int:
    root = run_dir / "checkpoints"
    if not root.is_dir():
        return 0
    found = [int(p.name.split("_")[1]) for p in root.glob("iter_*") if p.name.split("_")[1].isdigit()]
    return max(found, default=0)


@dataclass
class Driver:
    """One `emcluster train` process of the run, its output appended to `log`."""
    config: str
    run_dir: Path
    log: Path
    overrides: list[str] = field(default_factory=list)
    proc: subprocess.Popen | None = None

    def start(self, resume: bool = False) -> None:
        args = [sys.executable, "-m", "emcluster_dist", "train", self.config, "--run-dir", str(self.run_dir)]
        for o in self.overrides:
            args += ["--set", o]
        if resume:
            args.append("--resume")
        out = append_log(self.log)
        self.proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
                                     env={**os.environ, "PYTHONUNBUFFERED": "1"})
        out.close()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def running(self) -> bool:
        return self.proc.poll() is None


class Soak:
    def __init__(self, config: str, out: Path, seed: int = 0, kills: int = 13, overrides: list[str] = (),
                 stream=None, deadline_s: float = 1800.0):
        stream = sys.stdout if stream is None else stream
        from emcluster_dist import config as config_mod

        self.config, self.out, self.seed, self.stream = str(config), Path(out), seed, stream
        self.overrides = list(overrides)
        cfg = config_mod.load(self.config, self.overrides)
        # every kind of actor must be there to be hurt, and the run must be one that ends identical
        # after its faults (docs/fault-tolerance.md): replay actors with their rows on disk, collectors
        # in fixed order
        missing = [what for what, ok in (("replay.persist: true", cfg.replay.persist),
                                         ("runtime.collectors >= 1", cfg.runtime.collectors >= 1),
                                         ("runtime.collector_order: fixed", cfg.runtime.collector_order == "fixed"))
                   if not ok]
        if missing:
            raise ValueError(f"{self.config}: the soak needs {', '.join(missing)} (every actor kind, and a run "
                             "that a fault leaves identical); configs/chaos_soak.yaml has them")
        self.iterations = cfg.em.iterations
        self.hang_wait_s = (cfg.faults.m_step_stall_s or 600) + (cfg.faults.eval_timeout_s or 1800) + 60
        self.faults = plan(seed, self.iterations, kills)
        self.deadline = time.monotonic() + deadline_s
        self.stopped: list[int] = []             # SIGSTOPped pids, released at the end whatever happens
        self.unplanned: list[str] = []
        self.sigterm = {}

    def say(self, text: str) -> None:
        elapsed = f"{time.monotonic() - self.began:6.0f} s " if hasattr(self, "began") else ""
        print(f"soak: {elapsed}{text}", file=self.stream, flush=True)

    def run(self) -> dict:
        quiet = Driver(self.config, self.out / "undisturbed", self.out / "undisturbed.log", self.overrides)
        hurt = Driver(self.config, self.out / "disturbed", self.out / "disturbed.log", self.overrides)
        for d in (quiet, hurt):
            if d.run_dir.exists():
                raise FileExistsError(f"{d.run_dir} exists: the soak writes into a new directory (--out)")
        self.say(f"{len(self.faults)} faults over {self.iterations} iterations (seed {self.seed}): " +
                 ", ".join(f"{f.what}{' ' + f.kind if f.kind else ''}@{f.at}" for f in self.faults))
        start = self.began = time.monotonic()
        quiet.start()
        hurt.start()
        try:
            for fault in self.faults:
                self._wait_for(hurt, fault.at)
                if fault.what == "sigterm":
                    self._sigterm(hurt, fault)
                else:
                    self._hurt(hurt, fault)
                self.say(f"iteration {done_iterations(hurt.run_dir)}: {fault.done}")
            self._finish(hurt)
            code = quiet.proc.wait(timeout=max(1.0, self.deadline - time.monotonic()))
            if code != 0:
                raise RuntimeError(f"the undisturbed run failed (exit {code}; see {quiet.log})")
        finally:
            self._release()
            for d in (quiet, hurt):
                if d.proc is not None and d.running():
                    os.killpg(d.pid, signal.SIGKILL)
        report = self._compare(quiet.run_dir, hurt.run_dir)
        report["wall_s"] = time.monotonic() - start
        write_json_atomic(self.out / "report.json", report)
        self.say(report["line"])
        return report

    # ------------------------------------------------------------ faults

    def _check_deadline(self) -> None:
        if time.monotonic() > self.deadline:
            raise TimeoutError("the soak ran past its deadline")

    def _wait_for(self, driver: Driver, iteration: int) -> None:
        while done_iterations(driver.run_dir) < iteration:
            self._check_deadline()
            if not driver.running():
                self._unplanned(driver)
            time.sleep(0.05)

    def _unplanned(self, driver: Driver) -> None:
        """The disturbed run stopped without being told to: noted, and resumed (a run that stops with
        its checkpoint intact loses nothing, but the report says so)."""
        code = driver.proc.returncode
        if code == 0:
            raise RuntimeError("the disturbed run finished before every fault was injected (a longer run is needed)")
        lines = [line for line in driver.log.read_text().splitlines() if line.strip()]
        self.unplanned.append(f"exit {code}: {lines[-1] if lines else ''}")
        if len(self.unplanned) > 3:
            raise RuntimeError(f"the disturbed run stopped {len(self.unplanned)} times unplanned: {self.unplanned}")
        self.say(f"the disturbed run stopped unplanned ({self.unplanned[-1]}); resuming")
        driver.start(resume=True)

    def _hurt(self, driver: Driver, fault: Fault) -> None:
        rng = np.random.default_rng([self.seed, fault.at])
        # the kinds that work only during an M-step are hit while a learner is busy, so that a replay
        # actor dies inside the M-step (one that dies as it ends, before its rows are on disk, has that
        # M-step redone: docs/fault-tolerance.md)
        needs_m_step = fault.kind in ("replay", "collector")
        give_up = time.monotonic() + 60
        while True:
            self._check_deadline()
            if not driver.running():
                self._unplanned(driver)
            by_kind = actors_of(driver.pid)
            candidates = by_kind[fault.kind]
            hot = busy(candidates + (by_kind["learner"] if needs_m_step else []))
            learner_busy = any(p in hot for p in by_kind["learner"])
            ready = [p for p in candidates if p in hot and (learner_busy or not needs_m_step)]
            if ready or (candidates and time.monotonic() > give_up):
                break
        pool = ready or candidates
        pid = pool[int(rng.integers(len(pool)))]
        fault.pid, fault.inside = pid, bool(ready)
        where = "inside a call" if ready else "between calls"
        if fault.what == "kill":
            os.kill(pid, signal.SIGKILL)
            fault.done = f"killed {fault.kind} (pid {pid}) {where}"
            return
        os.kill(pid, signal.SIGSTOP)
        self.stopped.append(pid)
        began = time.monotonic()
        while procs.alive(pid) and time.monotonic() - began < self.hang_wait_s:
            self._check_deadline()
            if not driver.running():
                self._unplanned(driver)
            time.sleep(0.2)
        if procs.alive(pid):
            fault.done = f"hung {fault.kind} (pid {pid}) {where}: NOT replaced after {self.hang_wait_s:g} s"
        else:
            fault.done = f"hung {fault.kind} (pid {pid}) {where}: found and replaced in {time.monotonic() - began:.1f} s"

    def _sigterm(self, driver: Driver, fault: Fault) -> None:
        ray_procs = procs.descendants(driver.pid)
        began = time.monotonic()
        os.kill(driver.pid, signal.SIGTERM)
        try:
            code = driver.proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(driver.pid, signal.SIGKILL)
            driver.proc.wait()
            code = None
        stop_s = time.monotonic() - began
        while any(procs.alive(p) for p in ray_procs) and time.monotonic() - began < stop_s + 10:
            time.sleep(0.1)
        left = [p for p in ray_procs if procs.alive(p)]
        temp = sorted(p.name for p in (driver.run_dir / "checkpoints").glob(".tmp-*"))
        lines = driver.log.read_text().splitlines()
        said_resume = any("--resume" in line for line in lines[-5:])
        self.sigterm = {"exit": code, "stop_s": round(stop_s, 1), "processes_left": len(left), "temp_dirs": temp,
                        "resume_line": said_resume}
        fault.done = (f"SIGTERM of the driver: exit {code} in {stop_s:.1f} s, {len(left)} of its {len(ray_procs)} "
                      f"processes left 10 s later, temporary directories {temp or 'none'}, "
                      f"resume command {'printed' if said_resume else 'NOT printed'}; resuming")
        for p in left:                # not to disturb what follows; counted above
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
        driver.start(resume=True)

    def _finish(self, driver: Driver) -> None:
        while True:
            self._check_deadline()
            code = driver.proc.poll()
            if code == 0:
                return
            if code is not None:
                self._unplanned(driver)
            time.sleep(0.2)

    def _release(self) -> None:
        for pid in self.stopped:
            if procs.alive(pid):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass

    # ------------------------------------------------------------ the verdict

    def _compare(self, quiet: Path, hurt: Path) -> dict:
        import pyarrow.parquet as pq

        a, b = (json.loads((d / "summary.json").read_text()) for d in (quiet, hurt))
        differs = sorted(k for k in set(a) | set(b) if k not in UNSTABLE and a.get(k) != b.get(k))
        for table in sorted(p.name for p in (quiet / "metrics").glob("*.parquet")):
            if pq.read_table(quiet / "metrics" / table).to_pydict() != pq.read_table(hurt / "metrics" / table).to_pydict():
                differs.append(f"metrics/{table}")
        log = (self.out / "disturbed.log").read_text()
        failures = [line for line in log.splitlines() if line.startswith("warning: ") and "; recovering (failure" in line]
        kills = {k: sum(f.what == "kill" and f.kind == k for f in self.faults) for k in KINDS}
        inside = sum(f.what == "kill" and f.inside for f in self.faults)
        hangs = [f for f in self.faults if f.what == "hang"]
        found = sum("found and replaced" in f.done for f in hangs)
        clean = (self.sigterm.get("exit") == 143 and not self.sigterm.get("temp_dirs")
                 and self.sigterm.get("processes_left") == 0 and self.sigterm.get("resume_line"))
        identical = not differs
        line = (f"{sum(kills.values())} kills survived ({', '.join(f'{k} {n}' for k, n in kills.items())}; "
                f"{inside} inside a call), {found} of {len(hangs)} hangs found, SIGTERM "
                f"{'clean' if clean else 'NOT clean'} and resumed, {len(self.unplanned)} unplanned stops, "
                f"{len(failures)} failures counted, {b.get('iterations')} iterations: the summary and metric "
                f"tables are {'identical to' if identical else 'DIFFERENT from'} the undisturbed run's"
                + ("" if identical else f" ({', '.join(differs)})"))
        return {"identical": identical, "differs": differs, "kills": kills, "kills_inside_a_call": inside,
                "hangs": len(hangs), "hangs_found": found, "sigterm": self.sigterm, "sigterm_clean": bool(clean),
                "unplanned_stops": self.unplanned, "failures_counted": len(failures),
                "iterations": b.get("iterations"), "faults": [f.__dict__ for f in self.faults], "line": line,
                "passed": bool(identical and found == len(hangs) and clean)}
