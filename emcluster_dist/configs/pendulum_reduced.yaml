# A reduced pendulum EM run that finishes on 2 cores in well under 30 minutes (EM, SP and PPT
# together): the paper's TD3 settings and 7 lengths, but T_M = 5,000 steps, 10 iterations
# (5e4 steps per policy), a 2,000-step warm-up and 5 evaluation episodes per pair.
name: pendulum_reduced
seed: 0
tasks:
  kind: pendulum
  lengths: [0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]
algorithm:
  kind: td3
  hidden: [64, 64]
  lr: 3.0e-3
  batch_size: 128
  update_rate: 1.0
  policy_delay: 3
  warmup_steps: 2000
  buffer_capacity: 200000
em:
  strategy: em
  n_policies: 4
  steps_per_m_step: 5000
  eval_episodes: 5
  iterations: 10
runtime:
  evaluators: 2
# a stopped run resumes with its replays as they were (each replay actor logs to RUN_DIR/replay/, about
# 40 bytes per step): an uninterrupted run is the same with it as without it, bit for bit (checked on
# 2026-12-22: returns, assignments and E-step tables equal), and a resumed one goes on as it would have
replay:
  persist: true
