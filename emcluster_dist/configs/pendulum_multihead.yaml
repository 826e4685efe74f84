# Multi-head TD3 (paper A.2): per-task input and output layers around shared hidden layers,
# one replay ring of buffer_capacity per task; the first layer is widened until the network has at
# least the parameters of EM's four 64-64 TD3 agents (182 for 7 tasks; docs/deviations.md).
# One policy on all 7 lengths (em.strategy single), the Table 1 settings of configs/pendulum.yaml;
# batch_size transitions of every task in each update. Reduced budget: as configs/pendulum_reduced.yaml,
#   --set em.steps_per_m_step=5000 --set em.iterations=10 --set algorithm.warmup_steps=2000 \
#   --set algorithm.buffer_capacity=200000 --set em.eval_episodes=5
name: pendulum_multihead
seed: 0
tasks:
  kind: pendulum
  lengths: [0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]
  train_max_steps: 500
  eval_max_steps: 200
algorithm:
  kind: multihead_td3
  hidden: [96, 64]
  match_policies: 4
  match_hidden: [64, 64]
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
  buffer_capacity: 2000000
em:
  strategy: single
  steps_per_m_step: 50000
  eval_episodes: 20
  iterations: 40
runtime:
  evaluators: 2
# a stopped run resumes with its replays as they were (each replay actor logs to RUN_DIR/replay/, about
# 40 bytes per step): an uninterrupted run is the same with it as without it, bit for bit (checked on
# 2026-12-22: returns, assignments and E-step tables equal), and a resumed one goes on as it would have
replay:
  persist: true
