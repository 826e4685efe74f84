"""A node that leaves takes its actors and the run goes on; a learner and its replay share a node and
are replaced together when it is lost (a multi-node local cluster, ray.cluster_utils)."""

import subprocess
import sys

import pytest

from conftest import CONFIGS, ROOT


GRID = CONFIGS / "corner_grid.yaml"


@pytest.mark.slow
@pytest.mark.ray
def test_a_node_that_leaves_takes_its_actors_and_the_run_goes_on(tmp_path):
    script = tmp_path / "node_loss.py"
    script.write_text(NODE_LOSS)
    out = subprocess.run([sys.executable, str(script), str(GRID)], capture_output=True, text=True, timeout=240,
                         cwd=ROOT)
    lines = [l for l in out.stdout.splitlines() if l.startswith("RESULT")]
    assert lines, out.stdout[-3000:] + out.stderr[-3000:]
    assert lines[0] == "RESULT same True lost>0 True", out.stdout[-2000:] + out.stderr[-2000:]


NODE_LOSS = """
import sys
import numpy as np
import ray
from ray.cluster_utils import Cluster
from emcluster_dist import config as C
from emcluster_dist.driver import Driver
from emcluster_dist.runtime.inline import InlineWorkers
from emcluster_dist.runtime.ray_workers import RayWorkers
from emcluster_dist.tasks import make_task_set
sys.path.insert(0, "tests")
from conftest import RecordingObserver

cfg = C.load(sys.argv[1], ["em.iterations=4", "runtime.evaluators=2", "faults.max_failures=10",
                           "runtime.learner_cpus=0.25", "runtime.evaluator_cpus=0.25"])
names = make_task_set(cfg.tasks).names
reference = RecordingObserver()
Driver(cfg, names, InlineWorkers(cfg, 4), reference).run()

cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
node_a = cluster.add_node(num_cpus=2)
ray.init(address=cluster.address, logging_level="ERROR")
workers = RayWorkers.start(cfg, 4)

class LoseANode(RecordingObserver):
    def m_step(self, iteration, loop, results, wall_s):
        super().m_step(iteration, loop, results, wall_s)
        if iteration == 1:
            cluster.add_node(num_cpus=2)
            cluster.remove_node(node_a)

observed = LoseANode()
Driver(cfg, names, workers, observed).run()
same = all(np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])
           for a, b in zip(reference.e_steps, observed.e_steps, strict=True))
print("RESULT same", same, "lost>0", len(workers.budget.events) > 0)
print("EVENTS", workers.budget.events)
"""


@pytest.mark.slow
@pytest.mark.ray
def test_a_learner_and_its_replay_share_a_node_and_are_replaced_together_when_it_is_lost(tmp_path):
    script = tmp_path / "colocation.py"
    script.write_text(COLOCATION)
    out = subprocess.run([sys.executable, str(script), str(CONFIGS / "pendulum.yaml")],
                         capture_output=True, text=True, timeout=300, cwd=ROOT)
    lines = dict(l.split(" ", 1) for l in out.stdout.splitlines() if l.startswith("RESULT_"))
    assert "RESULT_after" in lines, out.stdout[-3000:] + out.stderr[-3000:]
    assert lines["RESULT_before"] == "together True groups True", lines
    # the node of policy 0's pair is lost between M-steps: the learners on it fail their next M-step (one
    # failure each) and are replaced together with their replays on the node left, each replay restored
    # from disk (the default replay.persist; its write had finished as the M-step before ended), so every
    # replay holds both M-steps' 300 rows
    after = lines["RESULT_after"]
    assert after.startswith("together True moved True sizes True failures "), out.stdout[-2000:]
    lost = int(after.split()[-1])
    assert lost in (1, 2) and "was lost and starts empty" not in out.stderr, out.stderr[-2000:]


# Two policies of TD3 with replay actors on a cluster of a CPU-less head and two 2-CPU nodes; between
# two M-steps the node holding policy 0's learner and replay is removed.
COLOCATION = """
import sys
import numpy as np
import ray
from ray.cluster_utils import Cluster
from emcluster_dist import config as C
from emcluster_dist.runtime.ray_workers import RayWorkers
sys.path.insert(0, "tests")
from conftest import PENDULUM, ray_workers

cfg = C.load(sys.argv[1], [*PENDULUM, "faults.max_failures=4", "runtime.learner_cpus=0.4", "runtime.evaluator_cpus=0.4",
                           "runtime.start_timeout_s=60"])   # all of it fits on one node
cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 0})
nodes = [cluster.add_node(num_cpus=2), cluster.add_node(num_cpus=2)]
ray.init(address=cluster.address, logging_level="ERROR")
workers = ray_workers(cfg, 2)          # the replay on disk (the default): in a temporary directory
plan = np.array([0, 1])
workers.train(0, plan)
where = workers.nodes()
# each actor runs in its policy's STRICT_PACK group
groups = [ray.get(a.__ray_call__.remote(lambda _: ray.util.get_current_placement_group().id.hex()))
          for a in [*workers.learners, *workers.replays]]
print("RESULT_before together", where["learner"] == where["replay"], "groups",
      groups[:2] == groups[2:] and len(set(groups)) == 2)
lost = next(n for n in nodes if n.node_id == where["learner"][0])
other = next(n for n in nodes if n is not lost)
cluster.remove_node(lost)
workers.train(1, plan)
where_after = workers.nodes()
sizes = ray.get([r.size.remote() for r in workers.replays])
print("RESULT_after together", where_after["learner"] == where_after["replay"], "moved",
      where_after["learner"][0] == other.node_id, "sizes", sizes == [600, 600], "failures", len(workers.budget.events))
print("EVENTS", where, where_after, workers.budget.events)
workers.close()
"""
