# The 1-D chain of paper A.1 / Figure 2: 51 states, start at 25, goal at either end, 10 tasks
# (reward periods 16, goal-only, 2, 4, 8; each with the right and the left goal), reference-code
# rewards (0.1 step cost, +20 at the goal, signed 1/distance at multiples of the period).
# n = 2 policies as in the paper's Figure 2 (the reference code's default is 4).
name: chain
seed: 0
tasks:
  kind: chain
  length: 51
  start: 25
  reward_periods: [16, 0, 2, 4, 8]
  step_cost: 0.1
  goal_reward: 20.0
  train_max_steps: 50
  eval_max_steps: 50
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
  n_policies: 2
  steps_per_m_step: 500
  eval_episodes: 3
  iterations: 200
runtime:
  address: null
  num_cpus: null
  evaluators: 2
