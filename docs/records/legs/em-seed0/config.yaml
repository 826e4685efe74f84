name: bipedal_legs_reduced
seed: 0
tasks:
  kind: bipedal_legs
  leg_lengths:
  - 25.0
  - 35.0
  - 45.0
  obstacle_spacings:
  - 0.0
  - 2.0
  - 4.0
  obstacle_height: 0.25
  obstacle_width: 0.4666666666666667
  first_obstacle: 9.333333333333334
  finish_x: 88.66666666666667
  energy_cost: 0.00035
  fall_penalty: 100.0
  train_max_steps: 2000
  eval_max_steps: 2000
algorithm:
  kind: td3
  hidden:
  - 400
  - 300
  lr: 0.001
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
  torch_threads: 1
em:
  strategy: em
  n_policies: 3
  max_policies: 8
  auto_tolerance: 0.05
  retire_after: null
  retire_warmup: null
  merge_trial: null
  steps_per_m_step: 20000
  eval_episodes: 5
  eval_steps: null
  iterations: 7
  task_sampling: uniform
  assignment: hard
  soft_temperature: 0.1
  e_step: full
  racing_confidence: 0.95
  racing_margin: 0.01
  racing_round: 2
  racing_share: 0.125
  schedule: sync
replay:
  actor: true
  chunk: 128
  prefetch: 32
  persist: false
  segment_rows: 50000
runtime:
  address: null
  num_cpus: null
  memory_gib: null
  evaluators: 1
  learner_cpus: 0.2857
  evaluator_cpus: 0.2857
  learner_gpus: 0.0
  evaluator_gpus: 0.0
  envs_per_actor: null
  eval_batch: fixed
  train_envs_per_actor: 1
  inference_dtype: auto
  collectors: 0
  collector_cpus: 0.2857
  collector_gpus: 0.0
  collector_sync_steps: 1000
  collector_order: arrival
  include_dashboard: false
  start_timeout_s: null
faults:
  max_failures: 3
  eval_timeout_s: 1800.0
  m_step_stall_s: 600.0
  on_nonfinite: stop
observe:
  tensorboard: true
  checkpoint_every: 1
  keep_checkpoints: 0
  progress_interval_s: 5.0
  plot_every: 100
  wandb:
    mode: 'off'
    project: emcluster_dist
    entity: null
