# BipedalWalker track and field (paper A.3; reference code 1.4): high jump, long jump, sprint, medium
# run, marathon and hurdles, leg length 45, flat ground, energy cost 3.5e-4, a fall -100, 2,000-step
# episodes. EM-TD3 with the paper's Table 2: 4 policies of (400, 300) actors and critics, lr 1e-3,
# batch 1,000, an update every 3 env steps, policy delay 3, exploration noise 0.1, target smoothing
# 0.2 clipped to +-0.5, gamma 0.99, a 5e6 replay per policy, T_M = 2e5 steps per policy, 20 greedy
# evaluation episodes per pair. 25 iterations = 2e7 env steps: days on 2 cores; a cluster job.
name: bipedal_track
seed: 0
tasks:
  kind: bipedal_track
  tasks: [high_jump, long_jump, sprint, medium_run, marathon, hurdles]
  leg_length: 45.0
  hurdle_height: 1.0
  hurdle_spacing: 4.0
  energy_cost: 3.5e-4
  fall_penalty: 100.0
  train_max_steps: 2000
  eval_max_steps: 2000
algorithm:
  kind: td3
  hidden: [400, 300]
  lr: 1.0e-3
  batch_size: 1000
  update_rate: 0.3333333333333333
  policy_delay: 3
  exploration_noise: 0.1
  target_noise: 0.2
  noise_clip: 0.5
  gamma: 0.99
  tau: 0.005
  warmup_steps: 10000
  random_warmup: true
  buffer_capacity: 5000000
em:
  strategy: em
  n_policies: 4
  steps_per_m_step: 200000
  eval_episodes: 20
  iterations: 25
runtime:
  evaluators: 2
