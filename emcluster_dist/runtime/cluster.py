"""Starting or joining Ray, and sizing the actors to the cluster."""
from __future__ import annotations

import contextlib
import logging
import os
import signal
import socket

import ray

from emcluster_dist import procs, stopping
from emcluster_dist.config import RuntimeConfig
from emcluster_dist.types import RunError


class ClusterError(RunError):
    """Ray could not be reached, or the run does not fit the cluster (a configuration problem)."""

    exit_code = 2


def _reachable(address: str, timeout_s: float = 5.0) -> str | None:
    """None if a TCP connection to `address` ("host:port" or "ray://host:port") opens and (host:port)
    answers as Ray's GCS does (gRPC), else why not.

    Ray itself retries an unreachable GCS, or a port that listens but is not Ray, for minutes; this
    check fails in seconds.
    "auto" and other forms without a port are left to Ray.
    """
    hostport = address.split("://", 1)[-1]
    host, sep, port = hostport.rpartition(":")
    if not sep or not port.isdigit():
        return None
    try:
        conn = socket.create_connection((host, int(port)), timeout=timeout_s)
    except OSError as e:
        return e.strerror or str(e) or type(e).__name__
    with conn:
        if address.startswith("ray://") or os.environ.get("RAY_USE_TLS", "0") not in ("0", ""):
            return None                 # Ray Client's server, or TLS: not plain gRPC to probe
        return _speaks_grpc(conn, timeout_s)


# HTTP/2's client preface and an empty SETTINGS frame: a gRPC server (Ray's GCS) answers with its own
# SETTINGS frame before any call, so before any token is asked for
_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])


def _speaks_grpc(conn: socket.socket, timeout_s: float) -> str | None:
    """None if the server on `conn` answers HTTP/2 (gRPC, as Ray's GCS does), else why not: Ray would
    retry something that listens but is not Ray for minutes (every ~40 s, with no end)."""
    try:
        conn.settimeout(timeout_s)
        conn.sendall(_PREFACE)
        head = b""
        while len(head) < 9:            # a frame's header is 9 bytes; a line of text says more
            got = conn.recv(64)
            if not got:
                break
            head += got
    except OSError as e:
        return f"it accepts connections but does not answer as Ray's GCS does ({e.strerror or e or type(e).__name__})"
    if len(head) >= 9 and head[3] == 4:         # a SETTINGS frame first
        return None
    said = head.split(b"\r\n")[0].decode(errors="replace")[:40] if head else "it closed the connection"
    return f"it accepts connections but is not a Ray cluster's GCS, which speaks gRPC (it said: {said!r})"


AGENTS = ("ray::DashboardAgent", "ray::RuntimeEnvAgent")


def orphaned_agents() -> list[int]:
    """This user's Ray agent processes whose raylet is gone: their parent (the raylet that started
    them) is no longer a raylet, they were handed to init. After a kill -9 of a driver that started
    a local instance, Ray 2.61's agents notice their raylet's death and log that they exit, but stay
    alive for a minute or two (measured: about 100 s)."""
    me = os.getuid()
    return [pid for pid in procs.pids()
            if procs.program(pid) in AGENTS and procs.owner(pid) == me and not _is_raylet(procs.parent(pid))]


def _is_raylet(pid: int | None) -> bool:
    return pid is not None and os.path.basename(procs.program(pid)) == "raylet"


def reap_orphaned_agents() -> int:
    """SIGKILL the orphaned agents (orphaned_agents); how many. Run before a local instance starts."""
    import signal

    count = 0
    for pid in orphaned_agents():
        try:
            os.kill(pid, signal.SIGKILL)
            count += 1
        except OSError:
            pass
    return count


def connect(rc: RuntimeConfig) -> None:
    """Start a local single-node Ray instance, or join the cluster at `rc.address`.

    A local instance is a real Ray (Ray 2.61 has no local_mode): separate
    worker processes, object store, scheduler. Token authentication stays at
    Ray's default; joining a cluster needs its token in RAY_AUTH_TOKEN or
    RAY_AUTH_TOKEN_PATH (docs/deploying.md).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    # A run makes actors only, each in a worker process of its own; the workers Ray prestarts for tasks
    # when a driver connects sit idle and cost CPU to start (a local start with six actors on 2 cores:
    # 11.5 CPU-s without them against 15.8 with, measured). Read by the raylet a local start launches.
    os.environ.setdefault("RAY_prestart_worker_first_driver", "0")
    common = dict(logging_level=logging.WARNING, log_to_driver=True)
    if rc.address:
        why = _reachable(rc.address)
        if why:
            raise ClusterError(f"runtime.address: cannot reach a Ray cluster at {rc.address} ({why})")
    try:
        if rc.address:
            ray.init(address=rc.address, **common)
        else:
            reap_orphaned_agents()          # a driver killed by kill -9 before this one left them
            memory = {"_memory": int(rc.memory_gib * 2**30)} if rc.memory_gib is not None else {}
            ray.init(address="local", num_cpus=rc.num_cpus or os.cpu_count() or 1,
                     include_dashboard=rc.include_dashboard, dashboard_host="127.0.0.1", **memory, **common)
    except SystemExit as e:
        # SIGTERM while ray.init ran: once Ray's own handler is in place it exits the process with code 15
        # and nothing said; before it, ours raises Terminated. Either way the start is abandoned (what it
        # started is stopped) and the stop is the CLI's one line and exit 143, as at any other moment.
        if e.code != signal.SIGTERM:
            raise
        _abandon_start()
        stopping.reinstall()
        raise stopping.Terminated() from None
    except KeyboardInterrupt:
        _abandon_start()
        stopping.reinstall()
        raise
    except Exception as e:       # Ray raises a bare Exception when its node does not start in time
        first = str(e).splitlines()[0] if str(e).strip() else type(e).__name__
        if rc.address:
            raise ClusterError(f"runtime.address: could not join the cluster at {rc.address}: {first}") from None
        raise ClusterError(f"runtime: could not start a local Ray instance: {first}") from None
    stopping.reinstall()        # ray.init installed a handler that aborts the process on SIGTERM


def _abandon_start() -> None:
    """Undo a ray.init stopped part-way: disconnect, and a local instance's processes stop with it.
    Its agents outlive a stopped raylet for a minute or two (orphaned_agents), handed to init, so
    every process this one started is listed first and killed where still alive after the stop."""
    started = procs.descendants(os.getpid())
    with contextlib.suppress(Exception):
        ray.shutdown()
    for pid in started:
        with contextlib.suppress(OSError):
            if procs.alive(pid):
                os.kill(pid, signal.SIGKILL)


# The longest stop waits for actor processes that Ray already reports dead to exit.
EXIT_WAIT_S = 5.0


def exiting_actors() -> list[int]:
    """Actor processes of the local instance this process started (its descendants titled
    `ray::ClassName`) that are still alive; the instance's idle workers and agents are not counted."""
    return [pid for pid in procs.descendants(os.getpid())
            if procs.program(pid).startswith("ray::") and procs.program(pid).split()[0] not in ("ray::IDLE", *AGENTS)
            and procs.alive(pid)]


def mute_worker_output() -> None:
    """Stop printing the actors' stdout and stderr in this driver (Ray's log_to_driver); their log
    files in Ray's session directory keep it. A no-op where Ray's dispatcher is not found."""
    try:
        from ray._private.ray_logging import global_worker_stdstream_dispatcher
    except ImportError:
        return
    global_worker_stdstream_dispatcher.remove_handler("ray_print_logs")


def shutdown() -> None:
    """Disconnect; a local instance this process started stops with it.

    Ray reports a killed actor dead at once, while its process takes a moment longer to exit
    (measured: 0.15 s for four busy actors on 2 idle cores, longer under load). A local instance
    stopped inside that moment takes the raylet from under workers still exiting. So the stop first
    waits, at most EXIT_WAIT_S, for the killed actors' processes to be gone. On a cluster
    (runtime.address) none are this process's descendants, and shutdown only disconnects."""
    if ray.is_initialized():
        procs.wait_gone(exiting_actors(), EXIT_WAIT_S)
        ray.shutdown()


def node_memory_bytes() -> int:
    """Physical memory of this machine."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")


def memory_limit_bytes(limits: tuple[str, ...] = CGROUP_LIMITS) -> int:
    """The memory this process may use: the machine's, or its container's cgroup limit where lower
    (v2 memory.max, v1 memory.limit_in_bytes; "max" and v1's huge "unlimited" leave the machine's)."""
    limit = node_memory_bytes()
    for path in limits:
        with contextlib.suppress(OSError, ValueError):
            limit = min(limit, int(open(path).read().strip()))
    return limit


def check_replay_memory(replay_bytes_per_policy: int, n_policies: int, available: int | None = None) -> None:
    """Refuse replay capacities a local instance cannot hold, with the figures: it holds every
    policy's buffer, within this machine's memory or its container's limit. Buffers are preallocated
    lazily by the OS, so a run that does not fit would otherwise die only once they fill. On a cluster
    (runtime.address) the nodes are judged once joined, each policy's buffer against every node's
    memory (placement.check_group_fits), not against the driver's host."""
    available = memory_limit_bytes() if available is None else available
    need = replay_bytes_per_policy * n_policies
    if need > 0.9 * available:
        raise ClusterError(f"algorithm.buffer_capacity: {n_policies} replay buffers need {need / 2**30:.1f} GiB; "
                           f"this machine has {available / 2**30:.1f} GiB for them"
                           + (" (its container's limit)" if available < node_memory_bytes() else ""))


def gib(nbytes: float) -> str:
    return f"{nbytes / 2**30:.3g} GiB"


def size_text(resources: dict[str, float]) -> str:
    """'2 CPU, 1 GPU, 3.2 GiB memory'."""
    parts = [f"{resources.get(k, 0.0):g} {k}" for k in ("CPU", "GPU") if k == "CPU" or resources.get(k)]
    return ", ".join(parts + [f"{gib(resources.get('memory', 0.0))} memory"])


def node_sizes() -> list[dict[str, float]]:
    """Every alive node's total CPU, GPU and memory (Ray's `memory` resource: what actors may ask for)."""
    return [{k: float(n["Resources"].get(k, 0.0)) for k in ("CPU", "GPU", "memory")}
            for n in ray.nodes() if n.get("Alive")]


def describe_nodes(nodes: list[dict[str, float]]) -> str:
    """'2 nodes: 2 CPU, 3.2 GiB memory; 16 CPU, 1 GPU, 60 GiB memory' (identical nodes counted once)."""
    sizes: dict[str, int] = {}
    for node in nodes:
        sizes[size_text(node)] = sizes.get(size_text(node), 0) + 1
    listed = "; ".join(f"{count} x {size}" if count > 1 else size for size, count in sizes.items())
    return f"{len(nodes)} node{'s' if len(nodes) != 1 else ''}: {listed}"
