"""emcluster_dist: unsupervised task clustering for multi-task RL, as an actor-learner system on Ray.

An agent of n policies learns a set of tasks by an EM loop: the E-step scores
every policy on every task and assigns each task to its best policy; the
M-step trains each policy on its assigned tasks. Ray runs the evaluators and
learners; see README.md.
"""
__version__ = "0.1.0"
