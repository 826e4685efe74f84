"""emcluster_dist: unsupervised task clustering for multi-task RL, as an actor-learner system on Ray.

An agent of n policies learns a set of tasks by an EM loop: the E-step scores
every policy on every task and assigns each task to its best policy; the
M-step trains each policy on its assigned tasks. Ray runs the evaluators and
learners; see README.md.
"""
__version__ = "0.1.0"

import os as _os

# Ray joins the cluster this process last used whenever a Ray call is made while not connected. Every
# entry point here connects explicitly (runtime.cluster.connect), so such a call is a bug: with this it
# fails at once instead of quietly running on another job's cluster (a sweep's run after Ctrl-C).
# Read by Ray when it is imported, hence here, before any module imports ray.
_os.environ.setdefault("RAY_ENABLE_AUTO_CONNECT", "0")
