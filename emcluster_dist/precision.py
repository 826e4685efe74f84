"""Which precision acting forward passes use (`runtime.inference_dtype`), chosen per actor.

`auto` (the default) picks bfloat16 where the hardware computes it natively, float32 elsewhere:

- on a CUDA device: bfloat16;
- on a CPU whose flags (/proc/cpuinfo) name native bfloat16 matrix or vector units, `amx_bf16`
  (Intel AMX) or `avx512_bf16` (AVX-512 BF16): bfloat16;
- on any other CPU (AVX2-only ones, many cloud AMD and older Intel nodes), where torch emulates
  bfloat16 and acting ran 6.8x slower than in float32 (docs/scaling.md): float32.

The choice is read from the flags, not timed, so the same machine kind always makes the same
choice. An explicit `bfloat16`, `float16` or `float32` is used as given. Acting in another
precision changes the greedy actions a little, so runs compare bit for bit only on one machine
kind under `auto`; set `float32` to compare runs across machine kinds.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

NATIVE_BF16_FLAGS = ("amx_bf16", "avx512_bf16")


@dataclass(frozen=True)
class Choice:
    """The precision an actor acts in, and why ("as configured", or what `auto` saw)."""

    dtype: str
    why: str


def cpu_flags(cpuinfo: Path = Path("/proc/cpuinfo")) -> set[str]:
    """The first CPU's flags (empty where /proc/cpuinfo is missing or unreadable: not Linux)."""
    try:
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("flags"):
                return set(line.partition(":")[2].split())
    except OSError:
        pass
    return set()


def choose(requested: str, device: str, flags: set[str] | None = None) -> Choice:
    """The acting precision for `requested` (runtime.inference_dtype) on `device` ("cpu" or "cuda");
    `flags`: the CPU's (default: this machine's)."""
    if requested != "auto":
        return Choice(requested, "as configured")
    if device == "cuda":
        return Choice("bfloat16", "auto: a CUDA device")
    have = cpu_flags() if flags is None else flags
    native = [f for f in NATIVE_BF16_FLAGS if f in have]
    if native:
        return Choice("bfloat16", f"auto: the CPU has {native[0]}")
    return Choice("float32", "auto: the CPU has no amx_bf16 or avx512_bf16")
