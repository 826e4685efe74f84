# The corner grid world of paper A.1 / Figure 1: 7x7, start at the centre, 12 goals (3 per corner).
# Tabular Q-learning, n = 4 policies, T_M = 500 steps per policy per M-step, 3 greedy evaluation
# episodes per (policy, task) pair. 200 iterations = 1e5 training steps per policy, the reference
# code's per-policy budget.
name: corner_grid
seed: 0
tasks:
  kind: corner_grid
  size: 7
  start: [3, 3]
  goals: [[0, 0], [1, 0], [0, 1], [0, 6], [1, 6], [0, 5], [6, 6], [5, 6], [6, 5], [6, 0], [5, 0], [6, 1]]
  goal_reward: 10.0
  train_max_steps: 50
  eval_max_steps: 7
algorithm:
  kind: tabular_q
  alpha: 0.2
  gamma: 0.9
  epsilon0: 0.2
  epsilon_decay: 1.0e-6
  # The time limit is part of these tasks (evaluation stops after a few steps), so training
  # treats it as terminal, as the reference code does. Bootstrapping through it makes hovering
  # next to a goal worth 1/(1 - gamma) = 10, the goal reward itself, and the greedy policy
  # then dawdles instead of finishing (docs/results.md).
  bootstrap_truncated: false
em:
  strategy: em
  n_policies: 4
  steps_per_m_step: 500
  eval_episodes: 3
  iterations: 200
runtime:
  address: null
  num_cpus: null
  evaluators: 2
