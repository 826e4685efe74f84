"""The EM logic: numpy only, no Ray, no torch, no files."""
from emcluster_dist.em.e_step import assign, task_weights, tasks_of
from emcluster_dist.em.m_step import SAMPLERS, make_sampler, policy_sampler
from emcluster_dist.em.strategies import STRATEGIES, make_strategy

__all__ = ["SAMPLERS", "STRATEGIES", "assign", "make_sampler", "make_strategy", "policy_sampler", "task_weights", "tasks_of"]
