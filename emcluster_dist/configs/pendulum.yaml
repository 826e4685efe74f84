# Pendulum lengths of paper A.2: 7 tasks with pole lengths 0.7 ... 1.3, TD3 with the paper's
# Table 1 hyperparameters (2x64 MLPs, lr 3e-3, batch 128, update rate 1, policy delay 3,
# sigma 0.05 / 0.1, noise clip 0.5, gamma 0.99, tau 0.005), n = 4, T_M = 5e4 steps per policy,
# 20 greedy evaluation episodes of 200 steps; training episodes of 500 steps (reference code).
# 40 iterations = 2e6 steps per policy, the reference code's per-policy budget. This is hours on
# 2 cores; see docs/results.md for a reduced run.
name: pendulum
seed: 0
tasks:
  kind: pendulum
  lengths: [0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]
  gravity: 10.0
  train_max_steps: 500
  eval_max_steps: 200
algorithm:
  kind: td3
  hidden: [64, 64]
  lr: 3.0e-3
  batch_size: 128
  update_rate: 1.0
  policy_delay: 3
  exploration_noise: 0.05
  target_noise: 0.1
  noise_clip: 0.5
  gamma: 0.99
  tau: 0.005
  warmup_steps: 10000
  random_warmup: true
  buffer_capacity: 2000000
em:
  strategy: em
  n_policies: 4
  steps_per_m_step: 50000
  eval_episodes: 20
  iterations: 40
runtime:
  evaluators: 2
