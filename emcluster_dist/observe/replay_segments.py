"""A replay buffer's transitions on disk: Arrow IPC segment files, written in the background.

Layout of `replay/policy_000/`:
    seg_000000000000_000000050000.arrow   rows [0, 50000) of everything the buffer was given
    seg_000000050000_000000053120.arrow   ...
    life_000001/seg_...                   the slot's replay since a split made it a copy of another's
                                          (em.n_policies grow: copy_from), numbered per run

A segment is one Arrow IPC file of one record batch, written under a
temporary name, fsynced and renamed, on a background thread so that the
replay actor keeps serving its learner while a large segment is written.
A ring replay's rows are transitions (obs, action, next_obs as fixed-size
float32 lists, reward, terminated, task); a frame replay's are the calls of
its log (frame_replay.FrameLog: op, stream, frame and next_frame as
fixed-size uint8 lists, action, reward, terminated, truncated, task),
compressed with zstd (frames are mostly zeros and repeats). Reading back
replays the rows in order into a fresh buffer, which rebuilds its rings
exactly (same rows, same cursors). Loading never unpickles.
"""
from __future__ import annotations

import os
import queue
import re
import threading
from pathlib import Path
from typing import Iterator

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

from emcluster_dist.frame_replay import FrameLog
from emcluster_dist.observe.files import fsync_dir
from emcluster_dist.types import TransitionBatch

NAME = re.compile(r"^seg_(\d{12})_(\d{12})\.arrow$")


def _table(batch: TransitionBatch) -> pa.RecordBatch:
    def vectors(x: np.ndarray) -> pa.Array:
        flat = np.ascontiguousarray(x, np.float32).reshape(len(x), -1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])
    return pa.record_batch({"obs": vectors(batch.obs), "action": vectors(batch.action),
                            "reward": pa.array(np.asarray(batch.reward, np.float32)),
                            "next_obs": vectors(batch.next_obs),
                            "terminated": pa.array(np.asarray(batch.terminated, np.bool_)),
                            "task": pa.array(np.asarray(batch.task, np.int16))})


def _frame_table(log: FrameLog) -> pa.RecordBatch:
    def frames(x: np.ndarray) -> pa.Array:
        flat = np.ascontiguousarray(x, np.uint8).reshape(len(x), -1)
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])
    return pa.record_batch({"op": pa.array(log.op), "stream_writer": pa.array(log.stream[:, 0]),
                            "stream_slot": pa.array(log.stream[:, 1]), "frame": frames(log.frame),
                            "next_frame": frames(log.next_frame), "action": pa.array(log.action),
                            "reward": pa.array(log.reward), "terminated": pa.array(log.terminated),
                            "truncated": pa.array(log.truncated), "task": pa.array(log.task)})


def _frame_log(rb: pa.RecordBatch, frame_shape: tuple) -> FrameLog:
    def col(name: str) -> np.ndarray:
        return rb.column(name).to_numpy(zero_copy_only=False)

    def frames(name: str) -> np.ndarray:
        return rb.column(name).flatten().to_numpy(zero_copy_only=False).reshape(len(rb), *frame_shape)
    return FrameLog(col("op"), np.stack([col("stream_writer"), col("stream_slot")], axis=1), frames("frame"),
                    frames("next_frame"), col("action"), col("reward"), col("terminated"), col("truncated"),
                    col("task"))


def _batch(rb: pa.RecordBatch, obs_shape: tuple, act_shape: tuple) -> TransitionBatch:
    def arr(name: str, shape: tuple) -> np.ndarray:
        col = rb.column(name)
        return col.flatten().to_numpy(zero_copy_only=False).reshape(len(rb), *shape)
    return TransitionBatch(arr("obs", obs_shape), arr("action", act_shape),
                           rb.column("reward").to_numpy(zero_copy_only=False),
                           arr("next_obs", obs_shape),
                           rb.column("terminated").to_numpy(zero_copy_only=False),
                           rb.column("task").to_numpy(zero_copy_only=False))


class SegmentFiles:
    """Segments of one replay buffer in `root`; `write` returns at once, `flush` waits for the disk."""

    def __init__(self, root: Path):
        self.root = Path(root)        # created by the first write, on the replay actor's node
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._writer, name="replay-segments", daemon=True)
        self._thread.start()

    def __getstate__(self):
        # Shipped to the replay actor before any use: only the directory travels; the thread starts there.
        return {"root": str(self.root)}

    def __setstate__(self, state):
        self.__init__(Path(state["root"]))

    def _writer(self) -> None:
        while True:
            start, batch = self._queue.get()
            try:
                if self._error is None:
                    self._write_now(start, batch)
            except BaseException as e:  # reported by the next flush, on the caller's thread
                self._error = e
            finally:
                self._queue.task_done()

    def _write_now(self, start: int, batch: TransitionBatch | FrameLog) -> None:
        self.root.mkdir(parents=True, exist_ok=True)
        rb = _frame_table(batch) if isinstance(batch, FrameLog) else _table(batch)
        self._write_segment(start, start + len(batch), rb)
        fsync_dir(self.root)

    def _write_segment(self, start: int, end: int, rb: pa.RecordBatch) -> None:
        """Rows [start, end) as one IPC file: temporary name, fsync, rename (the caller fsyncs the directory).
        A frame log's segment is compressed (zstd); a transition segment is not."""
        final = self.root / f"seg_{start:012d}_{end:012d}.arrow"
        tmp = self.root / f".{final.name}.tmp"
        options = ipc.IpcWriteOptions(compression="zstd" if "frame" in rb.schema.names else None)
        with open(tmp, "wb") as f:
            with ipc.new_file(f, rb.schema, options=options) as writer:
                writer.write_batch(rb)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)

    def write(self, start: int, batch: TransitionBatch | FrameLog) -> None:
        """Queue rows [start, start + len(batch)) for writing (transitions, or a frame replay's log)."""
        self._queue.put((start, batch))

    def flush(self) -> None:
        """Wait until every queued segment is on disk; raise the first write error, if any."""
        self._queue.join()
        if self._error is not None:
            e, self._error = self._error, None
            raise OSError(f"writing replay segments in {self.root} failed: {e}") from e

    def segments(self) -> list[tuple[int, int, Path]]:
        if not self.root.is_dir():
            return []
        found = []
        for p in self.root.iterdir():
            m = NAME.match(p.name)
            if m:
                found.append((int(m.group(1)), int(m.group(2)), p))
        return sorted(found)

    def _slices(self, rows: int, wanted: str = "were expected") -> Iterator[tuple[int, pa.RecordBatch]]:
        """(first row, its record batch) for rows [0, rows) in order, from the segments that hold them (a
        gap is an error; so is a shortfall: "... holds N rows on disk, `rows` `wanted`")."""
        expected = 0
        for start, end, path in self.segments():
            if start >= rows:
                break
            if start > expected:
                raise OSError(f"{self.root}: replay rows {expected}..{start} are missing")
            with pa.memory_map(str(path)) as source:
                reader = ipc.open_file(source)
                for i in range(reader.num_record_batches):
                    lo, hi = max(expected - start, 0), min(end, rows) - start
                    if hi > lo:
                        yield start + lo, reader.get_batch(i).slice(lo, hi - lo)
            expected = max(expected, min(end, rows))
        if expected < rows:
            raise OSError(f"{self.root}: replay holds {expected} rows on disk, {rows} {wanted}")

    def _record_batches(self, rows: int) -> Iterator[pa.RecordBatch]:
        """Rows [0, rows) in order, from the segments that hold them (a gap is an error)."""
        return (rb for _, rb in self._slices(rows))

    def read(self, rows: int, obs_shape: tuple, act_shape: tuple) -> Iterator[TransitionBatch]:
        """A ring replay's transitions [0, rows) in order."""
        for rb in self._record_batches(rows):
            yield _batch(rb, obs_shape, act_shape)

    def read_frames(self, rows: int, frame_shape: tuple) -> Iterator[FrameLog]:
        """A frame replay's log rows [0, rows) in order."""
        for rb in self._record_batches(rows):
            yield _frame_log(rb, frame_shape)

    def drop_from(self, rows: int) -> None:
        """Delete what lies at or after row `rows` (rows of an attempt that is being redone);
        a segment straddling it is cut."""
        for start, end, path in self.segments():
            if end <= rows:
                continue
            if start < rows:
                with pa.memory_map(str(path)) as source:
                    rb = ipc.open_file(source).get_batch(0)
                self._write_segment(start, rows, rb.slice(0, rows - start))
            path.unlink()
        if self.root.is_dir():
            fsync_dir(self.root)

    def copy_from(self, source: "SegmentFiles", rows: int) -> None:
        """Become a copy of `source`'s rows [0, rows) (em.n_policies grow: a child's replay from its
        parent's, which has them all on disk): whatever this directory held goes first, a segment
        straddling `rows` is cut, each file written as `write` does (temporary name, fsync, rename)."""
        self.flush()
        for _, _, path in self.segments():
            path.unlink()
        self.root.mkdir(parents=True, exist_ok=True)
        for start, rb in source._slices(rows, "were to be copied"):
            self._write_segment(start, start + rb.num_rows, rb)
        fsync_dir(self.root)

    def drop_before(self, rows: int) -> None:
        """Delete segments that end at or before row `rows` (overwritten in every buffer that may be restored)."""
        for _, end, path in self.segments():
            if end <= rows:
                path.unlink()


def segment_files_in(run_dir: Path):
    """(policy, life) -> the SegmentFiles of its replay under `run_dir`/replay/policy_NNN (for RayWorkers):
    life 0 the slot's own from the start, a later life the copy a split made (life_NNNNNN inside it)."""
    def files(policy: int, life: int = 0) -> SegmentFiles:
        root = Path(run_dir) / "replay" / f"policy_{policy:03d}"
        return SegmentFiles(root / f"life_{life:06d}" if life else root)

    return files
