# A 9x9 corner grid with three corner clusters (beyond the paper; docs/results.md, "A tree of
# clusters"): the corner grid world's tasks (paper A.1) at (0, 0), (0, 8) and (8, 8), three goals
# at each of those corners, the fourth corner left empty, the start in the middle. From the start
# a corner is 8 steps away, so evaluation episodes get 9 (the 7x7 grid's 7 for its 6). EM's true n
# is 3 here: `make results-grow` runs it against EM with n = 3 and a run grown from one policy.
name: corner_grid9
seed: 0
tasks:
  kind: corner_grid
  size: 9
  start: [4, 4]
  goals: [[0, 0], [1, 0], [0, 1], [0, 8], [1, 8], [0, 7], [8, 8], [7, 8], [8, 7]]
  goal_reward: 10.0
  train_max_steps: 50
  eval_max_steps: 9
algorithm:
  kind: tabular_q
  alpha: 0.2
  gamma: 0.9
  epsilon0: 0.2
  epsilon_decay: 1.0e-6
  # the time limit is part of these tasks, as in configs/corner_grid.yaml
  bootstrap_truncated: false
em:
  strategy: em
  n_policies: 3
  steps_per_m_step: 500
  eval_episodes: 3
  iterations: 200
runtime:
  evaluators: 2
