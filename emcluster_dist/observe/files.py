"""Atomic file writes: temporary name, fsync, rename, fsync of the directory."""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from emcluster_dist.types import RunError


class WriteError(RunError):
    """A run file could not be written (a full disk, a read-only mount): the old file is intact."""


def fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Replace `path` with `data`: a reader sees the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_dir(path.parent)
    except BaseException as e:      # a full disk, or an interrupt mid-write: no temporary file stays behind
        tmp.unlink(missing_ok=True)
        if isinstance(e, OSError):
            raise WriteError(f"could not write {path} ({e.strerror or e}); the file as it was before is intact; "
                             "free space, then continue with --resume") from None
        raise


def write_json_atomic(path: Path, obj: Any) -> None:
    write_bytes_atomic(path, (json.dumps(obj, indent=2) + "\n").encode())


def append_log(path: Path):
    """`path` opened for appending text, a line at a time (a child process's output, `emcluster bench
    walker`; a sweep's run's progress lines)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return open(path, "a", buffering=1)  # noqa: SIM115 (the caller closes it)
