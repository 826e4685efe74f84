# EM with a multi-task learner inside each cluster, the PCGrad variant (beyond the paper; its related
# work says PCGrad "can be combined with EM-clustering"): configs/pendulum_reduced.yaml with each of
# the 4 policies a PCGrad TD3 (every hidden layer shared by the policy's tasks, an output layer per
# task, one replay ring per task, batch_size transitions of each of its tasks per update, the tasks'
# gradients projected where they conflict) in place of plain TD3. Matched parameters: each policy's
# first layer is widened until it has at least one (64, 64) TD3 agent's (match_policies 1): hidden
# [59, 64] (`emcluster tasks configs/pendulum_reduced_em_pcgrad.yaml`). The same env steps (T_M =
# 5,000, 10 iterations, 2e5 in all). docs/results.md, "Beyond the paper".
name: pendulum_reduced_em_pcgrad
seed: 0
tasks:
  kind: pendulum
  lengths: [0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3]
algorithm:
  kind: pcgrad_td3
  hidden: [8, 64]
  match_policies: 1
  match_hidden: [64, 64]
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
replay:
  persist: true
