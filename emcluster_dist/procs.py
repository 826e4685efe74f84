"""This machine's processes as Linux's /proc shows them: the few facts the package reads about its own
local Ray's processes (the local start, the stop, the chaos soak). Every function answers for a
process that is gone meanwhile (None, "" or False) instead of raising."""
from __future__ import annotations

import os
import time
from pathlib import Path


def _stat(pid: int) -> list[str] | None:
    """/proc/PID/stat's fields after "pid (comm)": state, ppid, pgrp, session, ... (comm may hold spaces)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (OSError, IndexError):
        return None


def argv(pid: int) -> list[str]:
    """The process's command line (a Ray worker's first item is its title, `ray::ClassName.method`)."""
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return []
    return [a.decode(errors="replace") for a in raw.split(b"\0") if a]


def title(pid: int) -> str:
    """The command line as one string ("" for a process that is gone)."""
    return " ".join(argv(pid)).strip()


def program(pid: int) -> str:
    """The first item of the command line, stripped ("" for a process that is gone)."""
    args = argv(pid)
    return args[0].strip() if args else ""


def parent(pid: int) -> int | None:
    fields = _stat(pid)
    return int(fields[1]) if fields else None


def alive(pid: int) -> bool:
    """Running or sleeping: not gone, and not a zombie waiting for its parent."""
    fields = _stat(pid)
    return fields is not None and fields[0] != "Z"


def cpu_ticks(pid: int) -> int | None:
    """User plus system CPU time so far, in clock ticks."""
    fields = _stat(pid)
    return int(fields[11]) + int(fields[12]) if fields else None


def owner(pid: int) -> int | None:
    try:
        return os.stat(f"/proc/{pid}").st_uid
    except OSError:
        return None


def pids() -> list[int]:
    return [int(e.name) for e in os.scandir("/proc") if e.name.isdigit()]


def descendants(pid: int) -> list[int]:
    """Every process below `pid` (children, their children, ...), as the tree is now."""
    children: dict[int, list[int]] = {}
    for p in pids():
        ppid = parent(p)
        if ppid is not None:
            children.setdefault(ppid, []).append(p)
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


def in_session(sid: int) -> list[int]:
    """The processes of session `sid` (a process started with start_new_session=True leads one)."""
    out = []
    for p in pids():
        fields = _stat(p)
        if fields and int(fields[3]) == sid:
            out.append(p)
    return out


def wait_gone(wanted: list[int], timeout_s: float, poll_s: float = 0.02) -> list[int]:
    """Wait, at most `timeout_s`, until none of `wanted` is alive; those still alive."""
    deadline = time.monotonic() + timeout_s
    left = [p for p in wanted if alive(p)]
    while left and time.monotonic() < deadline:
        time.sleep(poll_s)
        left = [p for p in left if alive(p)]
    return left
