"""Past faults.max_failures the CLI exits 1 with one line and keeps its checkpoints (a real run whose
actors die)."""

import re
import subprocess
import sys

import pytest

from conftest import ROOT



@pytest.mark.slow
@pytest.mark.ray
def test_past_the_failure_budget_the_cli_exits_1_with_one_line_and_keeps_its_checkpoints(tmp_path):
    """The command line as a user runs it, with an evaluator that dies in the second E-step and a
    budget of no failures."""
    script = tmp_path / "budget.py"
    script.write_text(BUDGET_CLI)
    run_dir = tmp_path / "run"
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "died"), str(run_dir)], capture_output=True,
                         text=True, timeout=240, cwd=ROOT)
    assert out.returncode == 1, out.stdout[-2000:] + out.stderr[-2000:]
    errors = [l for l in out.stderr.splitlines() if l.startswith("emcluster: error: ")]
    assert len(errors) == 1 and "Traceback" not in out.stderr, out.stderr[-3000:]
    assert re.match(r"emcluster: error: evaluator \d died .*; that is failure 1, more than faults.max_failures=0: "
                    r"the run stops with its last checkpoint intact \(continue with --resume\)$", errors[0]), errors
    assert (run_dir / "checkpoints" / "iter_000001").is_dir() and not (run_dir / "summary.json").exists()


BUDGET_CLI = """
import sys
import ray
sys.path.insert(0, "tests")
from conftest import dies_once
from emcluster_dist import cli
from emcluster_dist.evaluator import Evaluator
from emcluster_dist.runtime import ray_workers

# an evaluator dies in its first work item of the second E-step (iteration 1)
ray_workers.EvaluatorActor = ray.remote(dies_once(Evaluator, "evaluate", lambda self, calls, args: args[0] == 1,
                                                  sys.argv[1]))
sys.exit(cli.main(["train", "corner_grid", "--set", "faults.max_failures=0", "--set", "em.iterations=3",
                   "--set", "runtime.num_cpus=2", "--set", "observe.tensorboard=false", "--run-dir", sys.argv[2]]))
"""
