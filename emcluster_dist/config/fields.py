"""The machinery every config section is built with: bounded fields, strict type coercion, one-line
errors (ConfigError names the field). Sections are plain dataclasses; `build` checks a raw mapping
against one, key by key."""
from __future__ import annotations

import dataclasses
import math
import reprlib
import types
import typing
from dataclasses import field
from typing import Any, Literal, Union


class ConfigError(ValueError):
    """A config that cannot be run; the message names the field."""


_SHOWN = reprlib.Repr()
for _limit, _n in (("maxlevel", 3), ("maxtuple", 6), ("maxlist", 6), ("maxdict", 6), ("maxset", 6),
                   ("maxstring", 60), ("maxlong", 40), ("maxother", 60)):
    setattr(_SHOWN, _limit, _n)         # Python 3.11's Repr takes no keywords


def shown(value: Any) -> str:
    """`value` as an error line shows it: its repr, cut short (a long list or string is a few elements
    and `...`), built without writing out the whole value."""
    return _SHOWN.repr(value)


def bounded(default: Any, *, ge: float | None = None, gt: float | None = None,
             le: float | None = None, lt: float | None = None) -> Any:
    """A dataclass field with range constraints checked at load time."""
    bounds = {k: v for k, v in dict(ge=ge, gt=gt, le=le, lt=lt).items() if v is not None}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=bounds)
    return field(default=default, metadata=bounds)


def listed(default: list) -> Any:
    return field(default_factory=lambda: [list(x) if isinstance(x, list) else x for x in default])


def _type_name(tp: Any) -> str:
    origin = typing.get_origin(tp)
    if origin is Literal:
        return " | ".join(repr(a) for a in typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return " or ".join(_type_name(a) for a in typing.get_args(tp))
    if origin is list:
        return f"list of {_type_name(typing.get_args(tp)[0])}"
    if tp is type(None):
        return "null"
    return getattr(tp, "__name__", str(tp))


def coerce(value: Any, tp: Any, path: str) -> Any:
    """Check `value` against the type hint `tp`; return it (ints widened to float where a float is asked)."""
    origin = typing.get_origin(tp)
    # a mapping where a value is asked: `--set observe.plot_every.x=1`, or a YAML block at a scalar key
    what = "is not a section, expected" if isinstance(value, dict) else "expected"
    bad = ConfigError(f"{path}: {what} {_type_name(tp)}, got {shown(value)}")
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise ConfigError(f"{path}: must be one of {_type_name(tp)}, got {shown(value)}")
        return value
    if origin in (Union, types.UnionType):
        args = typing.get_args(tp)
        if value is None and type(None) in args:
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return coerce(value, arg, path)
            except ConfigError:
                continue
        raise bad
    if origin is list:
        if not isinstance(value, list):
            raise bad
        (item,) = typing.get_args(tp)
        return [coerce(v, item, f"{path}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if not isinstance(value, bool):
            raise bad
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise bad
        return value
    if tp is float:
        # YAML 1.1 reads "1e-6" as a string; accept any string that is a plain number.
        if isinstance(value, str):
            try:
                value = float(value)
            except ValueError:
                raise bad from None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if not math.isfinite(value):
            raise ConfigError(f"{path}: must be a finite number, got {shown(value)}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise bad
        return value
    if dataclasses.is_dataclass(tp):          # a section inside a section (observe.wandb)
        return build(tp, value, path)
    raise ConfigError(f"{path}: unsupported field type {tp!r}")  # a programming error in this module


def check_bounds(value: Any, meta: Any, path: str) -> None:
    if value is None or not meta:
        return
    values = value if isinstance(value, list) else [value]
    for v in values:
        if isinstance(v, str):         # a literal beside a number (em.n_policies: auto)
            continue
        if "ge" in meta and v < meta["ge"]:
            raise ConfigError(f"{path}: must be >= {meta['ge']}, got {shown(value)}")
        if "gt" in meta and v <= meta["gt"]:
            raise ConfigError(f"{path}: must be > {meta['gt']}, got {shown(value)}")
        if "le" in meta and v > meta["le"]:
            raise ConfigError(f"{path}: must be <= {meta['le']}, got {shown(value)}")
        if "lt" in meta and v >= meta["lt"]:
            raise ConfigError(f"{path}: must be < {meta['lt']}, got {shown(value)}")


def build(cls: type, data: Any, path: str) -> Any:
    """An instance of the section dataclass `cls` from the raw mapping `data` at `path`; unknown keys,
    wrong types and values out of range raise ConfigError."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping, got {shown(data)}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ConfigError(f"{path}.{unknown[0]}: unknown key (known: {', '.join(fields)})")
    kwargs = {}
    for name, f in fields.items():
        if name not in data:
            continue
        value = coerce(data[name], hints[name], f"{path}.{name}")
        check_bounds(value, f.metadata, f"{path}.{name}")
        kwargs[name] = value
    return cls(**kwargs)


# The most tasks one list of a task set may name: far above any set in use (Atari has 57 games), low
# enough that a mistaken list cannot make thousands of environments and actors.
MAX_TASKS = 1000


def distinct(key: str, values: list) -> None:
    """A task list's own check: at most MAX_TASKS entries and none repeated (a task listed twice is
    the same task twice, whichever task set it is)."""
    if len(values) > MAX_TASKS:
        raise ConfigError(f"{key}: {len(values):,} entries; a task set takes at most {MAX_TASKS:,}")
    seen: dict = {}
    for i, v in enumerate(values):
        k = tuple(map(_task_key, v)) if isinstance(v, list) else _task_key(v)
        if k in seen:
            j = seen[k]
            if values[j] == v:
                raise ConfigError(f"{key}[{i}]: {shown(v)} repeats {key}[{j}]")
            raise ConfigError(f"{key}[{i}]: {shown(v)} is {shown(values[j])} ({key}[{j}]) to {TASK_DIGITS} significant "
                              "digits: one task twice, which no run can tell apart")
        seen[k] = i


TASK_DIGITS = 6      # task parameters closer than this (pole lengths 1.0 and 1.00000001) are one task


def _task_key(v):
    """What tells a task parameter apart from another: a number to TASK_DIGITS significant digits."""
    if isinstance(v, float):
        return float(f"{v:.{TASK_DIGITS}g}")
    return v
