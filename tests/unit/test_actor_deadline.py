"""The actors' start deadline (runtime.start_timeout_s): its defaults, generous when joining a cluster
(an autoscaler may be adding nodes). The deadline on real actors: tests/ray/test_actor_start.py."""

import pytest

from emcluster_dist import config as C
from emcluster_dist.runtime.actors import start_timeout_s

from conftest import CONFIGS


GRID = CONFIGS / "corner_grid.yaml"


def test_the_default_deadline_is_generous_on_a_cluster():
    assert start_timeout_s(None, local=True) == 300 and start_timeout_s(None, local=False) == 1800
    assert start_timeout_s(7.5, local=False) == 7.5
    assert C.load(GRID, ["runtime.start_timeout_s=12"]).runtime.start_timeout_s == 12
    with pytest.raises(C.ConfigError, match="runtime.start_timeout_s"):
        C.load(GRID, ["runtime.start_timeout_s=0"])
