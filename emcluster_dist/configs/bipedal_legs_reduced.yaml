# A reduced leg length x obstacles run (paper A.3's 9 tasks, configs/bipedal_legs.yaml's tasks) sized
# to finish inside one session on 2 cores (a session's processes end when it stops): n = 3
# policies, T_M = 20,000 steps per policy, 7 iterations (140,000 steps per policy, 420,000 in all,
# against the paper's 2e7), 5 greedy evaluation episodes per pair. TD3 with the settings shown to
# learn stock BipedalWalker-v3 on this machine (configs/walker_stock.yaml, the RL Baselines3 Zoo's:
# [400, 300], lr 1e-3, batch 256, an update per step, policy delay 2, gamma 0.98, 10,000 random
# steps first) instead of the paper's Table 2 (batch 1,000, an update every 3 steps): 4x cheaper
# per update, and at this budget an update per step matters more than the batch. 420,000 updates
# of batch 256 at an estimated 90 updates/s for three such learners on 2 cores (measured: 55 a
# core alone, 43-45 env steps/s a learner beside another process): about 78 minutes, plus 8
# E-steps of up to 135 episodes of 2,000 steps and the held-out scoring, about 95 minutes in all
# (an estimate; measured 2026-12-24: 82 minutes, 4,896 s, with three of its M-steps beside another
# run; docs/results.md). At 140,000 steps stock
# BipedalWalker-v3 is still learning here (docs/results.md: seed 0 at -75.0 after 149k steps, seed 1
# first above 200 at 137k), so this run shows learning and clusters, not walkers that have finished
# learning.
# `make results-walker` runs it.
name: bipedal_legs_reduced
seed: 0
tasks:
  kind: bipedal_legs
  leg_lengths: [25.0, 35.0, 45.0]
  obstacle_spacings: [0.0, 2.0, 4.0]
  obstacle_height: 0.25
  energy_cost: 3.5e-4
  fall_penalty: 100.0
  train_max_steps: 2000
  eval_max_steps: 2000
algorithm:
  kind: td3
  hidden: [400, 300]
  lr: 1.0e-3
  batch_size: 256
  update_rate: 1.0
  policy_delay: 2
  exploration_noise: 0.1
  target_noise: 0.2
  noise_clip: 0.5
  gamma: 0.98
  tau: 0.005
  warmup_steps: 10000
  random_warmup: true
  buffer_capacity: 400000
em:
  strategy: em
  n_policies: 3
  steps_per_m_step: 20000
  eval_episodes: 5
  iterations: 7
runtime:
  evaluators: 1
