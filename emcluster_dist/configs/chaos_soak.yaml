# The chaos soak's run (`emcluster soak`, docs/fault-tolerance.md): the pendulum at a small scale
# with every actor kind a fault can hit (evaluators, learners, replay actors, collectors), the
# replay on disk, collectors in fixed order (so the run is bit-reproducible and the disturbed run
# can be compared with the undisturbed one exactly), and deadlines short enough that hangs are
# found within seconds: 40 iterations of T_M = 400 steps, two policies on two pole lengths.
name: chaos_soak
seed: 0
tasks:
  kind: pendulum
  lengths: [0.8, 1.2]
  train_max_steps: 100
  eval_max_steps: 50
algorithm:
  kind: td3
  hidden: [64, 64]
  lr: 3.0e-3
  batch_size: 32
  warmup_steps: 200
  buffer_capacity: 20000
em:
  strategy: em
  n_policies: 2
  steps_per_m_step: 400
  eval_episodes: 2
  iterations: 40
runtime:
  evaluators: 2
  collectors: 1
  collector_sync_steps: 100
  collector_order: fixed
replay:
  persist: true
  segment_rows: 256
faults:
  max_failures: 100
  m_step_stall_s: 4
  eval_timeout_s: 8
