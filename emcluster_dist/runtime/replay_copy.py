"""A split's child gets its parent's replay (em.n_policies grow; RayWorkers.copy_policy): a copy, not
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

from emcluster_dist.runtime.faults import restore_floor_s


def copy_replay(workers, src: int, dst: int) -> None:
    """Policy `dst`'s replay becomes a copy of policy `src`'s (`workers`: RayWorkers)."""
    answer = workers._answer
    if workers.uses_replay_actors and workers.cfg.replay.persist:
        rows = answer(workers.replays[src].persist.remote(), f"the replay actor of policy {src}'s persist")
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
