"""Typed configuration: one dataclass per component, loaded from YAML.

A config file has the top-level keys `name` and `seed` and one section per
component: `tasks`, `algorithm`, `em`, `replay`, `runtime`, `faults`, `observe`.
The `tasks` and `algorithm` sections pick their dataclass by their `kind` key;
each kind's dataclass lives with its task set or algorithm (tasks/*.py,
algorithms/*.py), the others in config/sections.py. Every field has a default;
a file names only what it changes.

Loading is strict: an unknown key, a value of the wrong type, a value out of
range or an impossible combination raises `ConfigError` with one line naming
the field. Each section checks itself (its `check()`); the rules across
sections are config/rules.py. `--set section.key=value` overrides are applied
to the raw mapping before validation, so they are checked exactly like the file.
"""
from __future__ import annotations

import re

import dataclasses
import importlib
from collections.abc import Hashable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Iterator, Union

import yaml

from emcluster_dist.config.fields import ConfigError, build, check_bounds, coerce, shown
from emcluster_dist.config.rules import check_across
from emcluster_dist.config.sections import (EMConfig, FaultsConfig, ObserveConfig, ReplayConfig, RuntimeConfig,
                                            Strategy, WandbConfig)

if TYPE_CHECKING:
    from emcluster_dist.algorithms.iqn import IQNConfig
    from emcluster_dist.algorithms.multitask_td3 import MultiHeadTD3Config, PCGradTD3Config
    from emcluster_dist.algorithms.tabular_q import TabularQConfig
    from emcluster_dist.algorithms.td3 import TD3Config
    from emcluster_dist.tasks.atari import AtariTasks
    from emcluster_dist.tasks.bipedal import BipedalLegsTasks, BipedalTrackTasks
    from emcluster_dist.tasks.chain import ChainTasks
    from emcluster_dist.tasks.corner_grid import CornerGridTasks
    from emcluster_dist.tasks.gym_envs import GymTasks
    from emcluster_dist.tasks.minatar import MinAtarTasks
    from emcluster_dist.tasks.pendulum import PendulumTasks

    TaskConfig = Union[ChainTasks, CornerGridTasks, PendulumTasks, AtariTasks, BipedalTrackTasks, BipedalLegsTasks,
                       MinAtarTasks, GymTasks]
    AlgorithmConfig = Union[TabularQConfig, TD3Config, MultiHeadTD3Config, PCGradTD3Config, IQNConfig]


class Kinds(Mapping):
    """kind -> its section's dataclass, each imported from where it lives on first use (a run imports
    only its own task set's and algorithm's modules)."""

    def __init__(self, where: dict[str, str]):
        self.where = where

    def __getitem__(self, kind: str) -> type:
        module, _, name = self.where[kind].partition(":")
        return getattr(importlib.import_module(module), name)

    def __contains__(self, kind: object) -> bool:
        return kind in self.where

    def __iter__(self) -> Iterator[str]:
        return iter(self.where)

    def __len__(self) -> int:
        return len(self.where)


TASK_CONFIGS = Kinds({"chain": "emcluster_dist.tasks.chain:ChainTasks",
                      "corner_grid": "emcluster_dist.tasks.corner_grid:CornerGridTasks",
                      "pendulum": "emcluster_dist.tasks.pendulum:PendulumTasks",
                      "atari": "emcluster_dist.tasks.atari:AtariTasks",
                      "bipedal_track": "emcluster_dist.tasks.bipedal:BipedalTrackTasks",
                      "bipedal_legs": "emcluster_dist.tasks.bipedal:BipedalLegsTasks",
                      "minatar": "emcluster_dist.tasks.minatar:MinAtarTasks",
                      "gym": "emcluster_dist.tasks.gym_envs:GymTasks"})
ALGORITHM_CONFIGS = Kinds({"tabular_q": "emcluster_dist.algorithms.tabular_q:TabularQConfig",
                           "td3": "emcluster_dist.algorithms.td3:TD3Config",
                           "multihead_td3": "emcluster_dist.algorithms.multitask_td3:MultiHeadTD3Config",
                           "pcgrad_td3": "emcluster_dist.algorithms.multitask_td3:PCGradTD3Config",
                           "iqn": "emcluster_dist.algorithms.iqn:IQNConfig"})
KINDED: dict[str, Kinds] = {"tasks": TASK_CONFIGS, "algorithm": ALGORITHM_CONFIGS}
DEFAULT_KINDS = {"tasks": "corner_grid", "algorithm": "tabular_q"}


@dataclass
class Config:
    """A whole run."""

    name: str = "run"
    """Run name (letters, digits, '.', '_' and '-', not starting with '.'); the default run directory is runs/<name>-<timestamp>."""
    seed: int = field(default=0, metadata={"ge": 0, "lt": 2**63})
    """Root seed: every worker's stream is derived from it."""
    tasks: TaskConfig = field(default_factory=lambda: TASK_CONFIGS[DEFAULT_KINDS["tasks"]]())
    algorithm: AlgorithmConfig = field(default_factory=lambda: ALGORITHM_CONFIGS[DEFAULT_KINDS["algorithm"]]())
    em: EMConfig = field(default_factory=EMConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    faults: FaultsConfig = field(default_factory=FaultsConfig)
    observe: ObserveConfig = field(default_factory=ObserveConfig)


SECTIONS: dict[str, type] = {"em": EMConfig, "replay": ReplayConfig, "runtime": RuntimeConfig,
                             "faults": FaultsConfig, "observe": ObserveConfig}
_TOP = {"name": str, "seed": int}          # the top-level scalars and their types


def _build_kinded(section: str, data: Any) -> Any:
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{section}: expected a mapping, got {shown(data)}")
    registry = KINDED[section]
    kind = data.get("kind", DEFAULT_KINDS[section])
    if kind not in registry:
        raise ConfigError(f"{section}.kind: unknown {section} kind {shown(kind)} (known: {', '.join(registry)})")
    return build(registry[kind], {**data, "kind": kind}, section)


def check(cfg: Config) -> None:
    """The run's name, every section's own checks, in file order, then the rules across sections."""
    if not re.fullmatch(r"[A-Za-z0-9_-][A-Za-z0-9._-]{0,99}", cfg.name):
        # it names the default run directory (runs/<name>-<timestamp>): no path may hide in it
        raise ConfigError(f"name: {cfg.name!r} is not a plain name (letters, digits, '.', '_', '-', at most 100, "
                          "not starting with '.')")
    for name in ("tasks", "algorithm", *SECTIONS):
        section_check = getattr(getattr(cfg, name), "check", None)
        if section_check is not None:
            section_check()
    check_across(cfg)


def from_dict(data: Any) -> Config:
    """Build and check a Config from a plain mapping (as read from YAML)."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"config: expected a mapping at the top level, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(Config)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown key (known: {', '.join(sorted(known))})")
    kwargs: dict[str, Any] = {}
    for name, tp in _TOP.items():
        if name in data:
            kwargs[name] = coerce(data[name], tp, name)
            check_bounds(kwargs[name], Config.__dataclass_fields__[name].metadata, name)
    for name in KINDED:
        kwargs[name] = _build_kinded(name, data.get(name))
    for name, cls in SECTIONS.items():
        kwargs[name] = build(cls, data.get(name), name)
    cfg = Config(**kwargs)
    check(cfg)
    return cfg


def to_dict(cfg: Any) -> Any:
    """The resolved config as plain data (what is saved as config.yaml)."""
    return dataclasses.asdict(cfg)


class YAMLRefused(yaml.YAMLError):
    """YAML a config never needs: an alias, or a key given twice in one mapping."""


class _StrictLoader(yaml.SafeLoader):
    """Safe YAML less aliases (a few hundred bytes of nested anchors expand to gigabytes: 387 bytes
    took 11 s and 1.08 GB) and duplicate keys (which YAML lets the last one win, silently)."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise YAMLRefused(f"line {mark.line + 1}: an alias (*name); a config spells each value out")
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):
        seen: dict = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if isinstance(key, Hashable) and key in seen:
                raise YAMLRefused(f"line {key_node.start_mark.line + 1}: {shown(key)} is given twice in one mapping "
                                  f"(first on line {seen[key]})")
            seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep)


def parse_yaml(text: str):
    """A config's YAML (a file, or a --set value): safe, no aliases, no duplicate keys (YAMLRefused)."""
    return yaml.load(text, Loader=_StrictLoader)


def parse_override(item: str) -> tuple[list[str], Any]:
    """`section.key=value` -> (["section", "key"], value), the value parsed as YAML."""
    if "=" not in item:
        raise ConfigError(f"--set {shown(item)}: expected KEY=VALUE, e.g. em.n_policies=4")
    key, _, raw = item.partition("=")
    parts = [p for p in key.strip().split(".")]
    if not all(parts) or len(parts) > 3:
        raise ConfigError(f"--set {shown(item)}: KEY is 'name', 'seed', 'section.key' or 'section.part.key' "
                          "(observe.wandb.mode)")
    try:
        value = parse_yaml(raw) if raw.strip() else None
    except YAMLRefused as e:
        raise ConfigError(f"--set {key}: {e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"--set {key}: value is not valid YAML ({str(e).splitlines()[0]})") from None
    return parts, value


def apply_overrides(data: dict, overrides: list[str]) -> dict:
    """Apply `--set` items to a raw mapping (a copy is returned)."""
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in data.items()}
    for item in overrides:
        parts, value = parse_override(item)
        if len(parts) == 1:
            out[parts[0]] = value
            continue
        section, key = parts[0], parts[-1]
        current = out.get(section)
        if current is None:
            current = {}
        if not isinstance(current, dict):
            raise ConfigError(f"--set {'.'.join(parts)}: {section} is not a section")
        current = dict(current)
        if len(parts) == 3:                    # a part of a section (observe.wandb.mode)
            part = current.get(parts[1])
            if part is None:
                part = {}
            if not isinstance(part, dict):
                raise ConfigError(f"--set {'.'.join(parts)}: {section}.{parts[1]} is not a section")
            current[parts[1]] = {**part, key: value}
            out[section] = current
            continue
        if section in KINDED and key == "kind" and current.get("kind", DEFAULT_KINDS[section]) != value:
            # A new kind starts from that kind's defaults: the old kind's keys may not exist there.
            current = {}
        current[key] = value
        out[section] = current
    return out


BUILTIN_CONFIGS = Path(__file__).resolve().parent.parent / "configs"
"""The shipped configs (package data; `configs/` at the top of the repository links here)."""


def builtin_configs() -> list[str]:
    """Names of the shipped configs (`corner_grid`, `atari12`, ...)."""
    return sorted(p.stem for p in BUILTIN_CONFIGS.glob("*.yaml"))


def resolve_config(path: str | Path) -> Path:
    """A config file: `path` where it exists, else the shipped config it names, from any directory:
    `corner_grid`, `corner_grid.yaml` or `configs/corner_grid.yaml`."""
    p = Path(path)
    if p.is_file():
        return p
    name = p.name.removesuffix(".yaml").removesuffix(".yml")
    if str(p.parent) in (".", "configs") and (BUILTIN_CONFIGS / f"{name}.yaml").is_file():
        return BUILTIN_CONFIGS / f"{name}.yaml"
    raise ConfigError(f"{p}: no such config file, and no shipped config of that name "
                      f"(shipped: {', '.join(builtin_configs())})")


# a config is a few kilobytes; a larger file is a mistake (parsing 50 MB of YAML takes half a minute)
MAX_CONFIG_BYTES = 1 << 20


def read_yaml(path: str | Path) -> dict:
    """Read a config file's raw mapping (a path, or the name of a shipped config: resolve_config)."""
    p = resolve_config(path)
    try:
        size = p.stat().st_size
        if size > MAX_CONFIG_BYTES:
            raise ConfigError(f"{p}: {size:,} bytes; a config file is at most {MAX_CONFIG_BYTES:,}")
        data = parse_yaml(p.read_bytes().decode("utf-8"))
    except YAMLRefused as e:
        raise ConfigError(f"{p}: {e}") from None
    except yaml.YAMLError as e:
        raise ConfigError(f"{p}: not valid YAML ({str(e).splitlines()[0]})") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{p}: not UTF-8 text (byte {e.start}: {e.reason})") from None
    except OSError as e:
        raise ConfigError(f"{p}: cannot be read ({e.strerror or e})") from None
    return {} if data is None else data


def load(path: str | Path | None, overrides: list[str] = ()) -> Config:
    """Load a config file (or the defaults, for None), apply `--set` overrides and check the result."""
    data = read_yaml(path) if path is not None else {}
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: expected a mapping at the top level")
    return from_dict(apply_overrides(data, list(overrides)))


__all__ = ["ALGORITHM_CONFIGS", "BUILTIN_CONFIGS", "Config", "ConfigError", "DEFAULT_KINDS", "EMConfig", "FaultsConfig",
           "KINDED", "ObserveConfig", "WandbConfig", "ReplayConfig", "RuntimeConfig", "SECTIONS", "Strategy", "TASK_CONFIGS",
           "apply_overrides", "builtin_configs", "check", "from_dict", "load", "parse_override", "read_yaml",
           "resolve_config", "to_dict"]
