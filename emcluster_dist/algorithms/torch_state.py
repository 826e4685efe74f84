"""torch modules and optimizers as flat dicts of numpy arrays (a PolicyState's `arrays`), and back;
and the device a torch algorithm computes on.

Names are "<prefix>/<state_dict key>" for modules and "<prefix>/<param index>/<slot>" for
optimizer state, so a checkpoint is a plain .npz: nothing is pickled.
"""
from __future__ import annotations

import contextlib
import os

import numpy as np
import torch
from torch import nn

from emcluster_dist.types import PolicyState


def module_arrays(prefix: str, module: nn.Module) -> dict[str, np.ndarray]:
    return {f"{prefix}/{k}": v.detach().cpu().numpy().copy() for k, v in module.state_dict().items()}


def optimizer_arrays(prefix: str, opt: torch.optim.Optimizer) -> dict[str, np.ndarray]:
    out = {}
    for idx, state in opt.state_dict()["state"].items():
        for key, value in state.items():
            out[f"{prefix}/{idx}/{key}"] = torch.as_tensor(value).detach().cpu().numpy().copy()
    return out


def load_optimizer(prefix: str, opt: torch.optim.Optimizer, arrays: dict[str, np.ndarray]) -> None:
    state_dict = opt.state_dict()
    state: dict[int, dict[str, torch.Tensor]] = {}
    for name, value in arrays.items():
        if name.startswith(prefix + "/"):
            idx, key = name[len(prefix) + 1:].split("/")
            state.setdefault(int(idx), {})[key] = torch.from_numpy(np.array(value))
    state_dict["state"] = state
    opt.load_state_dict(state_dict)


def load_module(prefix: str, module: nn.Module, arrays: dict[str, np.ndarray]) -> None:
    module.load_state_dict({k.split("/", 1)[1]: torch.from_numpy(np.array(v))
                            for k, v in arrays.items() if k.split("/", 1)[0] == prefix})


def counters(algo) -> dict[str, int]:
    """A replay algorithm's step counters: env steps, updates, and where its current warm-up began."""
    return {"env_steps": algo.env_steps, "updates": algo.updates, "warm_from": algo.warm_from}


def load_counters(algo, counters: dict[str, int]) -> None:
    algo.env_steps = int(counters["env_steps"])
    algo.updates = int(counters["updates"])
    algo.warm_from = int(counters.get("warm_from", 0))       # a checkpoint from before warm_again: 0


def acting_record(prefix: str, module: nn.Module, algo) -> PolicyState:
    """The acting part of `algo`'s state: the module that chooses actions and the step counters."""
    return PolicyState(module_arrays(prefix, module), counters(algo))


def load_acting_record(prefix: str, module: nn.Module, algo, state: PolicyState) -> None:
    load_module(prefix, module, state.arrays)
    load_counters(algo, state.counters)


def torch_device(device: str) -> torch.device:
    """`device` as a torch device; "cuda" where torch sees none is refused with what it does see."""
    dev = torch.device(device)
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("a GPU was asked for (runtime.learner_gpus or collector_gpus), but torch in this "
                           "process sees no CUDA device "
                           f"(CUDA_VISIBLE_DEVICES={os.environ.get('CUDA_VISIBLE_DEVICES', 'unset')}, "
                           f"torch {torch.__version__})")
    return dev


INFERENCE_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "float16": torch.float16}


def acting_precision(device: torch.device, dtype: str):
    """The context acting forward passes run in: plain float32, or autocast to `dtype`
    (runtime.inference_dtype: bfloat16 on a CPU, bfloat16 or float16 on CUDA). Learning never uses it."""
    if dtype == "float32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=INFERENCE_DTYPES[dtype])
