"""SIGTERM as a clean stop: docker stop, a pod's deletion, `ray job stop` and a spot node's notice all
send it, and each must end a run the way Ctrl-C does (its last checkpoint intact, no temporary
files, the local Ray shut down, one line naming the resume command), with exit code 143.

`install()` makes SIGTERM raise `Terminated` (a KeyboardInterrupt, so every clean path that handles
Ctrl-C handles it too) in the main thread. Ray's own start-up installs a fatal-signal handler that
aborts the process on SIGTERM (exit 134, a stack trace), so the runtime installs this one again
after connecting (runtime/cluster.py). The first SIGTERM stops the run; further ones are ignored
while it cleans up (a pod's grace period ends with SIGKILL anyway).
"""
from __future__ import annotations

import signal
import threading

EXIT_TERMINATED = 128 + signal.SIGTERM        # 143


class Terminated(KeyboardInterrupt):
    """The process was sent SIGTERM."""


_received = False


def _on_sigterm(signum, frame) -> None:
    global _received
    signal.signal(signal.SIGTERM, signal.SIG_IGN)      # once: the clean-up runs undisturbed
    _received = True
    raise Terminated()


def terminated(interrupt: KeyboardInterrupt) -> bool:
    """Whether the stop was SIGTERM's. Not only a Terminated: a SIGTERM that arrives while the main
    thread is blocked in Ray (ray.get, ray.wait) reaches the caller as a plain KeyboardInterrupt,
    because Ray turns whatever a signal handler raises there into one (measured with Ray 2.61)."""
    return isinstance(interrupt, Terminated) or _received


_installed = False


def install() -> None:
    """SIGTERM raises Terminated in the main thread (a no-op elsewhere: only it may set handlers)."""
    global _installed
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)
        _installed = True


def reinstall() -> None:
    """`install` again where it was installed (the CLI's process), after something replaced it."""
    if _installed:
        install()


def exit_code(interrupt: KeyboardInterrupt) -> int:
    """143 for SIGTERM, 130 for Ctrl-C."""
    return EXIT_TERMINATED if terminated(interrupt) else 130


def what(interrupt: KeyboardInterrupt) -> str:
    return "stopped by SIGTERM" if terminated(interrupt) else "interrupted"
