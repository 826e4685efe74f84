"""The replays' rows in RayWorkers' policy states (replay.persist): the counters a checkpoint keeps
(`replay_rows`, and `replay_life` for a slot whose replay a split copied), the restore from them,
and a split's copies.

A split's child gets its parent's replay (em.n_policies grow; RayWorkers.copy_policy): a copy, not
a shared buffer, since parent and children are trained apart while the split is on trial.

- Replay actors with replay.persist (the default): the parent's rows are put on disk, copied into
  the child slot's next life (replay/policy_NNN/life_MMMMMM, numbered across the run: the slot's
  files the last checkpoint names stay as they were until a later checkpoint names the new life)
  and the child's replay rebuilt from them; its checkpoints then name its life (counter
  `replay_life`), and a resume restores from there.
- Replay actors without persistence: the buffer travels from the parent's actor to the child's
  through Ray's object store.
- The replay in the learners' processes (replay.actor false): the same, between learner actors.
"""
from __future__ import annotations

from ray.exceptions import RayTaskError

from emcluster_dist.runtime.faults import ReplayLost, RunDirectoryNotShared, failure_of, replays_see, restore_floor_s
from emcluster_dist.types import PolicyState

COUNTERS = ("replay_rows", "replay_life")


def with_replay_rows(states: list[PolicyState], rows: list[int], lives: list[int]) -> list[PolicyState]:
    """The states with each replay's row count on disk and, where a split copied it, its life."""
    return [PolicyState(s.arrays, {**s.counters, "replay_rows": int(n), **({"replay_life": life} if life else {})})
            for s, n, life in zip(states, rows, lives)]


def without_replay_rows(states: list[PolicyState]) -> list[PolicyState]:
    return [PolicyState(s.arrays, {k: v for k, v in s.counters.items() if k not in COUNTERS}) for s in states]


def restore_replays(workers, states: list[PolicyState]) -> None:
    """Each replay actor of `workers` (RayWorkers) rebuilt from disk to the rows its state names, from
    its life's segments; one line naming the policy where they are missing or damaged."""
    wanted = [int(s.counters.get("replay_rows", 0)) for s in states]
    for policy, s in enumerate(states):
        life = int(s.counters.get("replay_life", 0))
        if life != workers.replay_life[policy]:
            workers.replay_life[policy] = life
            workers.replays[policy].use_segments.remote(workers.replay_segments(policy, life))
    refs = [r.restore.remote(rows) for r, rows in zip(workers.replays, wanted)]
    for policy, (ref, rows) in enumerate(zip(refs, wanted)):
        try:
            workers._answer(ref, f"the replay actor of policy {policy}, restoring its rows from disk,",
                            restore_floor_s(rows))
        except RayTaskError as e:
            raise ReplayLost(f"replay.persist: the replay of policy {policy} cannot be restored to the "
                             f"{rows} rows its checkpoint names ({failure_of(e)[1]}): its segments under "
                             "the run directory's replay/ are missing or damaged; put them back, or start "
                             "the run again in a new directory") from None


def check_run_directory_shared(workers) -> None:
    """With replay.persist every replay actor of `workers` must see the run directory (the driver's): one
    that runs on a node with its own disk there stops the start, in one line."""
    run_dir = workers.replay_segments(0).root.parent.parent      # RUN_DIR/replay/policy_000
    blind = replays_see(workers.replays, run_dir,
                        lambda refs: workers._answer(refs, "a replay actor's look at the run directory"))
    if blind:
        workers.close()
        raise RunDirectoryNotShared(
            f"replay.persist: the replay actor of policy {blind[0]} runs on a node that does not see the run "
            f"directory {run_dir} (that node has its own disk there, where a resume elsewhere would not find the "
            "replay): put the run directory on storage every node mounts at the same path (docs/deploying.md), "
            "or set replay.persist=false")


def copy_replay(workers, src: int, dst: int, rows: int | None) -> None:
    """Policy `dst`'s replay becomes a copy of policy `src`'s (`workers`: RayWorkers); with replay.persist
    `rows` is the parent's row count, all of them on disk (RayWorkers._persist)."""
    answer = workers._answer
    if workers.uses_replay_actors and workers.cfg.replay.persist:
        lives = workers.replay_life
        lives[dst] = max(lives) + 1
        answer(workers.replays[dst].adopt.remote(workers.replay_segments(src, lives[src]), rows,
                                                  workers.replay_segments(dst, lives[dst])),
               f"the replay actor of policy {dst}, copying policy {src}'s {rows:,} rows,", restore_floor_s(rows))
    elif workers.uses_replay_actors:
        answer(workers.replays[dst].load.remote(workers.replays[src].dump.remote()),
               f"the replay actor of policy {dst}, copying policy {src}'s buffer,")
    else:
        answer(workers.learners[dst].load_replay.remote(workers.learners[src].dump_replay.remote()),
               f"the learner of policy {dst}, copying policy {src}'s replay,")
