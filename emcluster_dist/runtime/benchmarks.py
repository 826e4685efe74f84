"""The actors `emcluster bench` times that a run does not make: Ray's side of bench.py, which only
measures and prints."""
from __future__ import annotations

import ray

from emcluster_dist.config import Config
from emcluster_dist.learner import replay_spec
from emcluster_dist.runtime.actors import Ask, kill_and_release, start_timeout_s, wait_started
from emcluster_dist.runtime.ray_workers import CollectorActor, EvaluatorActor, replay_actor_class
from emcluster_dist.runtime.replay_client import RemoteReplay
from emcluster_dist.types import Collected, EvalResult, PolicyState


class AtariProbe:
    """`bench atari`'s actors: a batched evaluator acting in bfloat16 (one CPU), the same in float32,
    and a collector feeding a frame replay actor (no CPUs asked: they run one at a time)."""

    def __init__(self, cfg: Config, cfg32: Config, task_set, state: PolicyState, acting: PolicyState):
        spec = replay_spec(cfg, task_set)
        self.cfg = cfg
        self.evaluators = {"bfloat16": EvaluatorActor.options(num_cpus=1).remote(cfg),
                           "float32": EvaluatorActor.options(num_cpus=0).remote(cfg32)}
        self.replay = replay_actor_class(spec.service).options(num_cpus=0).remote(*spec.args)
        self.collector = CollectorActor.options(num_cpus=0).remote(
            cfg, 0, 0, RemoteReplay(self.replay, spec.service, cfg.replay.chunk, cfg.replay.prefetch, stream=0))
        self.started = [(Ask("evaluator", "bfloat16", {"CPU": 1}), self.evaluators["bfloat16"]),
                        (Ask("evaluator", "float32"), self.evaluators["float32"]),
                        (Ask("replay", "0"), self.replay), (Ask("collector", "0"), self.collector)]
        wait_started(self.started, start_timeout_s(cfg.runtime.start_timeout_s, cfg.runtime.address is None))
        self.state_ref, self.acting_ref = ray.put(state), ray.put(acting)

    def evaluate(self, dtype: str, iteration: int, games: list[int]) -> list[EvalResult]:
        """Policy 0 (the state given) on `games`, by the evaluator acting in `dtype`."""
        return ray.get(self.evaluators[dtype].evaluate.remote(iteration, 0, self.state_ref, games))

    def collect(self, iteration: int, plan, steps: int) -> Collected:
        """A collector round of `steps` with the acting state given, until its chunks are in the replay."""
        got = ray.get(self.collector.collect.remote(iteration, plan, self.acting_ref, steps))
        ray.get(self.replay.size.remote())
        return got

    def sample(self, game: int, seed: int) -> list | None:
        """replay.prefetch batches for `game`'s head from the frame replay actor (stacks rebuilt there)."""
        return ray.get(self.replay.sample.remote(self.cfg.replay.prefetch, self.cfg.algorithm.batch_size, game, seed))

    def close(self) -> None:
        kill_and_release(self.started)
