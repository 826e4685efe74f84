# TD3 on stock BipedalWalker-v3 (gymnasium.make, its own terrain, reward and 1,600-step limit) as a
# single task through this system: a learner and its replay actor on Ray, the E-step as the learning
# curve. The RL Baselines3 Zoo's TD3 settings for that environment (hyperparams/td3.yml), so that
# `emcluster bench walker` compares it with Stable-Baselines3 at one budget (make results-walker).
# One difference: the Zoo updates after each episode (train_freq [1, episode], gradient_steps
# -1); this system updates once per env step, and the benchmark runs SB3 the same way.
name: walker_stock
seed: 0
tasks:
  kind: gym
  envs: [BipedalWalker-v3]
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
  buffer_capacity: 200000
em:
  strategy: single
  steps_per_m_step: 10000
  eval_episodes: 5
  iterations: 30
runtime:
  evaluators: 1
