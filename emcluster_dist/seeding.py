"""Seeds derived from (root seed, role, indices).

Every random stream in a run comes from here, so that one root seed fixes the
whole run and no two workers share a stream (habit 8 in STYLE.md). A stream is
named by its role and integer indices, never by which process happens to run
it: the evaluator that scores (policy 2, task 5) in E-step 7 draws the same
numbers whichever actor, node or retry computes it.
"""
from __future__ import annotations

import zlib

import numpy as np


def _role_key(role: str) -> int:
    # crc32 is stable across processes and Python versions (unlike hash()).
    return zlib.crc32(role.encode("utf-8"))


def seed_sequence(root: int, role: str, *indices: int) -> np.random.SeedSequence:
    """The SeedSequence of stream `role` at `indices` under `root`."""
    return np.random.SeedSequence(entropy=int(root), spawn_key=(_role_key(role), *map(int, indices)))


def rng(root: int, role: str, *indices: int) -> np.random.Generator:
    """A fresh numpy Generator for stream `role` at `indices`."""
    return np.random.Generator(np.random.PCG64(seed_sequence(root, role, *indices)))

