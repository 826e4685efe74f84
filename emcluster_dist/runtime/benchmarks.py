"""The actors `emcluster bench` times that a run does not make: Ray's side of bench.py, which only
measures and prints."""
from __future__ import annotations

import time
from contextlib import contextmanager

import numpy as np
import ray

from emcluster_dist.config import Config
from emcluster_dist.learner import replay_spec
from emcluster_dist.runtime.actors import Ask, kill_and_release, start_timeout_s, wait_started
from emcluster_dist.runtime.ray_workers import CollectorActor, EvaluatorActor, replay_actor_class
from emcluster_dist.runtime.replay_client import RemoteReplay
from emcluster_dist.types import Collected, EvalResult, PolicyState


class AtariProbe:
    """`bench atari`'s actors: a batched evaluator acting in bfloat16 (one CPU), the same in float32,
    the bfloat16 one again under each config of `more` (by name), an evaluator per row count of
    `by_rows` (its config: runtime.envs_per_actor set, the precision auto), and a collector feeding a
    frame replay actor, under `collecting` (default `cfg`: a run's collector acts in the config's
    precision, `auto` where it is left alone) (no CPUs asked: they run one at a time)."""

    def __init__(self, cfg: Config, cfg32: Config, task_set, state: PolicyState, acting: PolicyState,
                 by_rows: dict[int, Config] | None = None, more: dict[str, Config] | None = None,
                 collecting: Config | None = None):
        spec = replay_spec(cfg, task_set)
        self.cfg = cfg
        self.evaluators = {"bfloat16": EvaluatorActor.options(num_cpus=1).remote(cfg),
                           "float32": EvaluatorActor.options(num_cpus=0).remote(cfg32),
                           **{name: EvaluatorActor.options(num_cpus=0).remote(c) for name, c in (more or {}).items()}}
        self.by_rows = {k: EvaluatorActor.options(num_cpus=0).remote(c) for k, c in (by_rows or {}).items()}
        self.replay = replay_actor_class(spec.service).options(num_cpus=0).remote(*spec.args)
        self.collector = CollectorActor.options(num_cpus=0).remote(
            collecting or cfg, 0, 0, RemoteReplay(self.replay, spec.service, cfg.replay.chunk, cfg.replay.prefetch,
                                                  stream=0))
        self.started = [(Ask("evaluator", "bfloat16", {"CPU": 1}), self.evaluators["bfloat16"]),
                        *((Ask("evaluator", name), e) for name, e in self.evaluators.items() if name != "bfloat16"),
                        (Ask("replay", "0"), self.replay), (Ask("collector", "0"), self.collector),
                        *((Ask("evaluator", f"{k} rows"), e) for k, e in self.by_rows.items())]
        wait_started(self.started, start_timeout_s(cfg.runtime.start_timeout_s, cfg.runtime.address is None))
        self.state_ref, self.acting_ref = ray.put(state), ray.put(acting)

    def evaluate(self, name: str, iteration: int, games: list[int]) -> list[EvalResult]:
        """Policy 0 (the state given) on `games`, by the evaluator acting in `name` (a dtype) or made
        from `more`'s config of that name."""
        return ray.get(self.evaluators[name].evaluate.remote(iteration, 0, self.state_ref, games))

    def evaluate_rows(self, rows: int, iteration: int, games: list[int]) -> list[EvalResult]:
        """Policy 0 on `games` by the evaluator that plays `rows` of them together."""
        return ray.get(self.by_rows[rows].evaluate.remote(iteration, 0, self.state_ref, games))

    def collect(self, iteration: int, plan, steps: int) -> Collected:
        """A collector round of `steps` with the acting state given, until its chunks are in the replay."""
        got = ray.get(self.collector.collect.remote(iteration, plan, self.acting_ref, steps))
        ray.get(self.replay.size.remote())
        return got

    def fill_replay(self, rows: int, frame_shape: tuple[int, int], game: int = 0) -> int:
        """Add `rows` synthetic rows (random frames, episodes of 500 steps) to `game`'s ring, so batches
        are drawn from a ring the size of a run's; its rows after."""
        from emcluster_dist.frame_replay import FrameSteps

        rng = np.random.default_rng(0)
        for start in range(0, rows, 1000):
            n = min(1000, rows - start)
            frames = rng.integers(0, 256, (n, *frame_shape), dtype=np.uint8)
            end = (np.arange(start, start + n) % 500) == 499
            ray.get(self.replay.add.remote(FrameSteps(frames, np.zeros(n, np.int64), np.zeros(n, np.float32), frames,
                                                      np.zeros(n, np.bool_), end, np.full(n, game, np.int64))))
        return int(ray.get(self.replay.size.remote()))

    def sample(self, game: int, seed: int, fresh: bool = False) -> list | None:
        """replay.prefetch batches for `game`'s head from the frame replay actor (stacks rebuilt there),
        as learners get them (built in arrays the actor reuses) or, `fresh`, in new arrays (draw)."""
        n, size = self.cfg.replay.prefetch, self.cfg.algorithm.batch_size
        if fresh:
            return ray.get(self.replay.draw.remote(n, size, game, np.random.default_rng(seed)))
        return ray.get(self.replay.sample.remote(n, size, game, seed))

    def in_process_s(self, game: int, seed: int, batches: int = 200) -> float:
        """Seconds per batch drawn as a learner that holds its replay (replay.actor false, LocalReplay)
        draws them: one per update, in the replay's own process (here the actor's, on its filled ring)."""
        size = self.cfg.algorithm.batch_size

        def timed(server) -> float:
            rng = np.random.default_rng(seed)
            start = time.perf_counter()
            for _ in range(batches):
                server.draw(1, size, game, rng, reuse=True)     # as LocalReplay.sample draws
            return (time.perf_counter() - start) / batches

        return float(ray.get(self.replay.__ray_call__.remote(timed)))

    def close(self) -> None:
        kill_and_release(self.started)


class _Fetcher:
    """A learner's side of a replay actor alone: the batches it fetches, timed."""

    def __init__(self, client: RemoteReplay):
        self.client = client

    def node(self) -> str:
        return ray.get_runtime_context().get_node_id()

    def fetch(self, batches: int, batch_size: int, task: int, seed: int) -> float:
        """Seconds per batch over `batches` batches, fetched as a learner does (RemoteReplay: prefetched)."""
        rng = np.random.default_rng(seed)
        self.client.drain()
        start = time.perf_counter()
        for _ in range(batches):
            if self.client.sample(batch_size, rng, task) is None:
                raise RuntimeError("the replay has no usable batch yet")
        return (time.perf_counter() - start) / batches


FetcherActor = ray.remote(_Fetcher)


class ColocationProbe:
    """`bench colocation`'s actors on a cluster of two nodes: a frame replay actor and a collector that
    fills it on node `near`, and two learner-side fetchers of its batches, one on `near` (co-located,
    as the placement plan puts them) and one on `far` (another node)."""

    def __init__(self, cfg: Config, task_set, near: str, far: str):
        from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

        def on(node):
            return {"num_cpus": 0, "scheduling_strategy": NodeAffinitySchedulingStrategy(node, soft=False)}

        spec = replay_spec(cfg, task_set)
        self.cfg, self.service = cfg, spec.service
        self.replay = replay_actor_class(spec.service).options(**on(near)).remote(*spec.args)
        client = RemoteReplay(self.replay, spec.service, cfg.replay.chunk, cfg.replay.prefetch, stream=0)
        self.collector = CollectorActor.options(**on(near)).remote(cfg, 0, 0, client)
        self.fetchers = {where: FetcherActor.options(**on(node)).remote(
            RemoteReplay(self.replay, spec.service, cfg.replay.chunk, cfg.replay.prefetch))
            for where, node in (("co-located", near), ("other node", far))}
        self.started = [(Ask("replay", "0"), self.replay), (Ask("collector", "0"), self.collector),
                        *((Ask("fetcher", where), f) for where, f in self.fetchers.items())]
        wait_started(self.started, start_timeout_s(cfg.runtime.start_timeout_s, False))

    def nodes(self) -> dict[str, str]:
        return dict(zip(self.fetchers, ray.get([f.node.remote() for f in self.fetchers.values()])))

    def fill(self, plan, acting: PolicyState, steps: int) -> int:
        """The collector plays `steps` steps into the replay; its rows after."""
        ray.get(self.collector.collect.remote(0, plan, ray.put(acting), steps))
        return int(ray.get(self.replay.size.remote()))

    def fetch(self, where: str, batches: int, seed: int) -> float:
        return ray.get(self.fetchers[where].fetch.remote(batches, self.cfg.algorithm.batch_size, 0, seed))

    def close(self) -> None:
        kill_and_release(self.started)


@contextmanager
def two_node_cluster(cpus_per_node: int = 1):
    """A local Ray cluster of a CPU-less head and two nodes (separate raylets and object stores on this
    machine, so objects between them travel over loopback as between machines); yields the two nodes'
    ids and shuts it down after."""
    from ray.cluster_utils import Cluster

    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
    try:
        nodes = [cluster.add_node(num_cpus=cpus_per_node) for _ in range(2)]
        ray.init(address=cluster.address, logging_level="ERROR")
        yield [n.node_id for n in nodes]
    finally:
        ray.shutdown()
        cluster.shutdown()
