"""The EM logic: numpy only, no Ray, no torch, no files."""
from emcluster_dist.em.e_step import assign, task_weights, tasks_of
from emcluster_dist.em.m_step import SAMPLERS, make_sampler, policy_sampler
from emcluster_dist.em.rules import Rules, build_rules, build_strategy, policies_of, returns_matrix
from emcluster_dist.em.strategies import STRATEGIES, make_strategy

__all__ = ["SAMPLERS", "STRATEGIES", "Rules", "assign", "build_rules", "build_strategy", "make_sampler",
           "make_strategy", "policies_of", "policy_sampler", "returns_matrix", "task_weights", "tasks_of"]
