"""observe.callbacks (emcluster_dist/callbacks.py): users' code at each E-step's, M-step's and the
run's end sees what the run's own records hold; a bad path is refused before the run starts and a
callback that raises stops the run in one line."""

import io
import json
import re

import pyarrow.parquet as pq
import pytest

from emcluster_dist import config as C
from emcluster_dist.config import ConfigError
from emcluster_dist.em import policies_of
from emcluster_dist.runner import train
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.tasks import make_task_set
from emcluster_dist.types import RunError

from conftest import CONFIGS

import callback_example


GRID = CONFIGS / "corner_grid.yaml"


def run(tmp_path, *callbacks, iterations=3):
    cfg = C.load(GRID, [f"em.iterations={iterations}", f"observe.callbacks={list(callbacks)}"])
    ts = make_task_set(cfg.tasks)
    return train(cfg, ts, tmp_path / "run", False, io.StringIO(),
                 workers=InlineWorkers(cfg, policies_of(cfg.em, len(ts.names))))


def test_each_hook_sees_what_the_runs_own_tables_and_summary_hold(tmp_path):
    callback_example.SEEN.clear()
    summary = run(tmp_path, "callback_example:Recording")
    seen = callback_example.SEEN
    assert [s[0] for s in seen] == ["e", "m", "e", "m", "e", "m", "e", "end"]
    e_steps = [s for s in seen if s[0] == "e"]
    returns = pq.read_table(tmp_path / "run" / "metrics" / "returns.parquet").to_pydict()
    assert [s[1] for s in e_steps] == [0, 1, 2, 3]
    tasks = make_task_set(C.load(GRID).tasks).names
    for it, env_steps, assigned, assignment in (s[1:] for s in e_steps):       # as returns.parquet has them
        rows = {(returns["task"][i], returns["policy"][i]): i for i, x in enumerate(returns["iteration"]) if x == it}
        assert {t: returns["return"][rows[t, p]] for t, p in zip(tasks, assignment)} == pytest.approx(assigned)
        assert {returns["env_steps"][i] for i in rows.values()} == {env_steps}
    m_steps = [s for s in seen if s[0] == "m"]
    assert [s[1] for s in m_steps] == [0, 1, 2] and all(s[3] > 0 for s in m_steps)
    assert m_steps[-1][2] == summary["env_steps"] == e_steps[-1][2]
    assert seen[-1] == ("end", 3, summary["held_out_mean"])
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["held_out_mean"] == summary["held_out_mean"]
    assert tuple(summary["assignment"]) == e_steps[-1][4]


def test_a_bad_callback_path_is_refused_before_the_run_and_one_that_raises_stops_it_in_one_line(tmp_path):
    for path, why in (("callback_example", "is not package.module:Name"),
                      ("no_such_module:Thing", "could not be made (ModuleNotFoundError"),
                      ("callback_example:Missing", "could not be made (AttributeError"),
                      ("callback_example:Nothing", "has none of on_e_step, on_m_step, on_run_end")):
        with pytest.raises(ConfigError, match=rf"observe.callbacks: .*{re.escape(why)}") as e:
            run(tmp_path / path.replace(":", "_"), path)
        assert "\n" not in str(e.value)
        assert not (tmp_path / path.replace(":", "_") / "run" / "checkpoints").exists()   # no step was run
    with pytest.raises(RunError, match=r"observe.callbacks: callback_example:Failing.on_m_step raised ValueError: "
                                       r"no room for the report; the run stops with its last checkpoint intact"):
        run(tmp_path / "failing", "callback_example:Failing")
    assert (tmp_path / "failing" / "run" / "checkpoints").exists()          # the first E-step's is kept
