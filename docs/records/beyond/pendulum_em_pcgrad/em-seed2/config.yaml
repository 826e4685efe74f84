name: pendulum_reduced_em_pcgrad
seed: 2
tasks:
  kind: pendulum
  lengths:
  - 0.7
  - 0.8
  - 0.9
  - 1.0
  - 1.1
  - 1.2
  - 1.3
  gravity: 10.0
  train_max_steps: 500
  eval_max_steps: 200
algorithm:
  kind: pcgrad_td3
  hidden:
  - 8
  - 64
  lr: 0.003
  batch_size: 128
  update_rate: 1.0
  policy_delay: 3
  exploration_noise: 0.05
  target_noise: 0.1
  noise_clip: 0.5
  gamma: 0.99
  tau: 0.005
  warmup_steps: 2000
  random_warmup: true
  buffer_capacity: 200000
  torch_threads: 1
  match_policies: 1
  match_hidden:
  - 64
  - 64
em:
  strategy: em
  n_policies: 4
  max_policies: 8
  auto_tolerance: 0.05
  retire_after: null
  retire_warmup: null
  merge_trial: null
  split_gain: 0.25
  split_trial: null
  grow_warmup: null
  steps_per_m_step: 5000
  eval_episodes: 5
  eval_steps: null
  held_out_episodes: null
  iterations: 10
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
  persist: true
  segment_rows: 50000
runtime:
  address: null
  num_cpus: null
  memory_gib: null
  evaluators: 2
  learner_cpus: 0.1
  evaluator_cpus: 0.1
  learner_gpus: 0.0
  evaluator_gpus: 0.0
  envs_per_actor: null
  eval_batch: fixed
  train_envs_per_actor: 1
  inference_dtype: auto
  collectors: 0
  collector_cpus: 0.1
  collector_gpus: 0.0
  collector_sync_steps: 1000
  collector_order: fixed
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
  callbacks: []
