"""observe.wandb's config: off by default, set with three-part keys, and refused in one line without
the wandb package. A W&B offline run: tests/system/test_wandb_e2e.py."""

import pytest

from emcluster_dist import config as C

from conftest import CONFIGS


GRID = CONFIGS / "corner_grid.yaml"


def test_observe_wandb_is_off_by_default_and_parts_of_it_are_set_with_three_part_keys():
    assert C.load(GRID).observe.wandb.mode == "off"
    cfg = C.load(GRID, ["observe.wandb.mode=offline", "observe.wandb.project=grid", "observe.wandb.entity=lab"])
    assert (cfg.observe.wandb.mode, cfg.observe.wandb.project, cfg.observe.wandb.entity) == ("offline", "grid", "lab")
    assert C.to_dict(cfg)["observe"]["wandb"] == {"mode": "offline", "project": "grid", "entity": "lab"}
    assert C.from_dict(C.to_dict(cfg)) == cfg                     # config.yaml reads back
    for bad, words in [("observe.wandb.mode=on", "observe.wandb.mode: must be one of 'off' | 'offline' | 'online'"),
                       ("observe.wandb.colour=1", "observe.wandb.colour: unknown key"),
                       ("observe.wandb=3", "observe.wandb: expected a mapping"),
                       ("observe.wandb.project=", "observe.wandb.project: expected str"),
                       ("a.b.c.d=1", "KEY is 'name', 'seed', 'section.key' or 'section.part.key'")]:
        with pytest.raises(C.ConfigError, match=words.replace("|", r"\|").replace("(", r"\(")):
            C.load(GRID, [bad])


def test_w_and_b_without_its_package_is_refused_at_load_with_one_line(monkeypatch):
    import importlib.util

    from emcluster_dist import runner

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "wandb" else real(name, *a))
    with pytest.raises(C.ConfigError, match=r"observe.wandb.mode: offline needs the wandb package: pip install"):
        runner.load_config(str(GRID), ["observe.wandb.mode=offline"])
