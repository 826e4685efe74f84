"""Which precision acting forward passes use (`runtime.inference_dtype`), chosen per actor.

`auto` (the default) picks bfloat16 where the hardware computes it natively, float32 elsewhere:

- on a CUDA device of compute capability 8.0 or later (Ampere on: A100, A10, L4, H100), which has
  native bfloat16: bfloat16; on an older one (T4 7.5, V100 7.0), which emulates it: float32;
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


NATIVE_BF16_CUDA = (8, 0)       # compute capability from which CUDA devices compute bfloat16 natively


def cuda_capability() -> tuple[int, int] | None:
    """The current CUDA device's compute capability, or None where there is none."""
    try:
        import torch

        return tuple(torch.cuda.get_device_capability()) if torch.cuda.is_available() else None
    except Exception:           # no CUDA build, no driver
        return None


def choose(requested: str, device: str, flags: set[str] | None = None,
           capability: tuple[int, int] | None = None) -> Choice:
    """The acting precision for `requested` (runtime.inference_dtype) on `device` ("cpu" or "cuda");
    `flags`: the CPU's (default: this machine's); `capability`: the CUDA device's (default: this one's)."""
    if requested != "auto":
        return Choice(requested, "as configured")
    if device == "cuda":
        cc = cuda_capability() if capability is None else capability
        if cc is not None and tuple(cc) >= NATIVE_BF16_CUDA:
            return Choice("bfloat16", f"auto: a CUDA device of compute capability {cc[0]}.{cc[1]}")
        where = f"{cc[0]}.{cc[1]}" if cc is not None else "unknown"
        return Choice("float32", f"auto: a CUDA device of compute capability {where}, below 8.0 (no native bfloat16)")
    have = cpu_flags() if flags is None else flags
    native = [f for f in NATIVE_BF16_FLAGS if f in have]
    if native:
        return Choice("bfloat16", f"auto: the CPU has {native[0]}")
    return Choice("float32", "auto: the CPU has no amx_bf16 or avx512_bf16")
