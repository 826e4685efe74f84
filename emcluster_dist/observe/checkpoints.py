"""Checkpoints: one directory per saved iteration, written atomically, loaded without pickle.

Layout of `checkpoints/iter_000012/` (the state after 12 iterations):
    policy_000.npz ...   each policy's arrays (np.savez, loaded with allow_pickle=False)
    loop.json            counters, per-policy counters, the format version
    history.npz          returns (E-steps x policies x tasks) and assignments (E-steps x tasks)
    MANIFEST.json        sha256 of every file above; written last, so its presence marks completion

The directory is written under a temporary name, every file fsynced, then
renamed into place. A directory without a valid manifest (a crash mid-write,
a truncated or altered file) is skipped with a warning and the previous one
is used.
"""
from __future__ import annotations

import hashlib
import io
import json
import os
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from emcluster_dist.observe.files import fsync_dir
from emcluster_dist.types import LoopState, PolicyState, RunError

FORMAT = 1
NAME = re.compile(r"^iter_(\d{6,})$")


class CheckpointError(RunError):
    """A checkpoint could not be written or read."""


@dataclass
class Checkpoint:
    path: Path
    loop: LoopState
    states: list[PolicyState]


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


class CheckpointStore:
    def __init__(self, root: Path, keep: int = 0):
        self.root = Path(root)
        self.keep = keep
        self.root.mkdir(parents=True, exist_ok=True)

    def save(self, loop: LoopState, states: list[PolicyState]) -> Path:
        """Write the checkpoint of `loop.iteration` completed iterations; prune to `keep`."""
        final = self.root / f"iter_{loop.iteration:06d}"
        tmp = self.root / f".tmp-{final.name}"
        if tmp.exists():
            shutil.rmtree(tmp)
        files: dict[str, bytes] = {f"policy_{i:03d}.npz": _npz_bytes(s.arrays) for i, s in enumerate(states)}
        files["history.npz"] = _npz_bytes({
            "returns": np.stack(loop.returns) if loop.returns else np.zeros((0, len(states), 0)),
            "assignments": np.stack(loop.assignments).astype(np.int64) if loop.assignments else np.zeros((0, 0), np.int64),
        })
        files["loop.json"] = json.dumps({
            "format": FORMAT, "iteration": loop.iteration, "env_steps": loop.env_steps,
            "eval_steps": loop.eval_steps, "eval_steps_full": loop.eval_steps_full, "wall_time_s": loop.wall_time_s,
            "policy_counters": [s.counters for s in states],
            "resumes": loop.resumes, "warmed_again": loop.warmed_again,
        }, indent=2).encode()
        manifest = json.dumps({"format": FORMAT, "files": {n: _sha256(b) for n, b in files.items()}},
                              indent=2).encode()
        try:
            tmp.mkdir()
            for name, data in [*files.items(), ("MANIFEST.json", manifest)]:
                with open(tmp / name, "wb") as f:
                    f.write(data)
                    f.flush()
                    os.fsync(f.fileno())
            fsync_dir(tmp)
            if final.exists():  # an earlier attempt at the same iteration (e.g. a redone one after resume)
                shutil.rmtree(final)
            os.rename(tmp, final)
            fsync_dir(self.root)
        except BaseException as e:     # an interrupted write (Ctrl-C, SIGTERM) leaves no temporary directory either
            shutil.rmtree(tmp, ignore_errors=True)
            if not isinstance(e, OSError):
                raise
            previous = [p.name for p in self.list() if p != final]
            intact = f"the previous checkpoint {previous[-1]} is intact" if previous else "no earlier checkpoint exists"
            raise CheckpointError(f"could not write checkpoint {final.name} ({e.strerror or e}); {intact}; "
                                  "free space, then continue with --resume") from None
        self._prune(final)
        return final

    def _prune(self, newest: Path) -> None:
        """Keep `keep` checkpoints: `newest` (just written, so valid) and the ones before it. Directories
        numbered after it are left alone: an invalid one a resume skipped is written again when the run
        gets there, and none of them may count against `keep` (they would push out valid ones)."""
        if self.keep <= 0:
            return
        number = int(NAME.match(newest.name).group(1))
        older = [p for p in self.list() if int(NAME.match(p.name).group(1)) < number]
        for path in older[:max(0, len(older) - (self.keep - 1))]:
            shutil.rmtree(path, ignore_errors=True)

    def remove_unfinished(self) -> None:
        """Delete temporary directories of writes that never finished (a driver killed mid-write)."""
        for path in self.root.glob(".tmp-iter_*"):
            shutil.rmtree(path, ignore_errors=True)

    def list(self) -> list[Path]:
        """Checkpoint directories, oldest first (valid or not)."""
        found = [p for p in self.root.iterdir() if p.is_dir() and NAME.match(p.name)]
        return sorted(found, key=lambda p: int(NAME.match(p.name).group(1)))

    def load(self, path: Path) -> Checkpoint:
        """Read and verify one checkpoint; raises CheckpointError naming what is wrong."""
        try:
            manifest = json.loads((path / "MANIFEST.json").read_text())
            blobs = {}
            for name, digest in manifest["files"].items():
                data = (path / name).read_bytes()
                if _sha256(data) != digest:
                    raise CheckpointError(f"{path.name}/{name}: checksum mismatch")
                blobs[name] = data
            meta = json.loads(blobs["loop.json"])
            if meta.get("format") != FORMAT:
                raise CheckpointError(f"{path.name}: format {meta.get('format')!r}, expected {FORMAT}")
            with np.load(io.BytesIO(blobs["history.npz"]), allow_pickle=False) as h:
                returns, assignments = h["returns"], h["assignments"]
            states = []
            for i, counters in enumerate(meta["policy_counters"]):
                with np.load(io.BytesIO(blobs[f"policy_{i:03d}.npz"]), allow_pickle=False) as z:
                    states.append(PolicyState({k: z[k] for k in z.files}, {k: int(v) for k, v in counters.items()}))
        except CheckpointError:
            raise
        except (OSError, KeyError, ValueError, json.JSONDecodeError) as e:
            raise CheckpointError(f"{path.name}: unreadable ({type(e).__name__}: {e})") from None
        loop = LoopState(iteration=int(meta["iteration"]), env_steps=int(meta["env_steps"]),
                         eval_steps=int(meta["eval_steps"]),
                         # a checkpoint from before racing E-steps: every E-step was full
                         eval_steps_full=int(meta.get("eval_steps_full", meta["eval_steps"])),
                         wall_time_s=float(meta["wall_time_s"]),
                         returns=list(returns), assignments=list(assignments),
                         # a checkpoint from before these records: none known
                         resumes=list(meta.get("resumes", [])), warmed_again=list(meta.get("warmed_again", [])))
        return Checkpoint(path, loop, states)

    def latest(self, warn=print) -> Checkpoint | None:
        """The newest checkpoint that verifies; invalid newer ones are reported through `warn`."""
        for path in reversed(self.list()):
            try:
                return self.load(path)
            except CheckpointError as e:
                warn(f"warning: skipping checkpoint {e}")
        return None
