"""No wait for an actor is without a limit: actors Ray cannot place stop the start with one line
naming them, a constructor that raises is reported at once, and closing workers leaves every
resource free for the next ones (the `bench estep` hang: a second set of workers asking for the
whole cluster while the first set's evaluator was still alive)."""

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
