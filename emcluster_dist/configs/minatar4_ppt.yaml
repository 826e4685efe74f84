# Figure 6 on MinAtar at equal trainable parameters (paper A.4: "each approach has the same number of
# total tunable parameters"): the four games of docs/results.md's MinAtar runs, 1M frames in all per
# strategy (250k a game on average), T_M = 50,000 per policy. EM with n = 2 at the MinAtar network's
# size (configs/minatar4.yaml) sets the count: 2 x 200,719 = 401,438 trainable parameters; PPT's
# four policies (configs/minatar4_ppt.yaml) and SP's one (configs/minatar4_sp.yaml) are scaled by
# algorithm.width to meet it (`emcluster tasks CONFIG` prints each count). Channels come in whole
# numbers, so PPT's nearest is 10 channels and 84 hidden units: 385,611 (-3.94%; 11 channels gives
# +5.62%); SP's 24 channels and 193 units: 400,927 (-0.13%). The held-out score plays at least 10
# whole episodes per game (em.held_out_episodes), where the 2,000-step E-step budget holds one of
# freeway's 2,500-step episodes. The earlier Figure 6 runs (configs/minatar.yaml at width 1 for all
# three: PPT 797,071, EM 401,438, SP 200,719) compared unmatched counts (docs/results.md).
# This one: PPT, a policy per game, 5 iterations, width 0.653.
name: minatar4_ppt
seed: 0
tasks:
  kind: minatar
  games: [asterix, breakout, freeway, space_invaders]
  sticky_actions: 0.1
  max_episode_steps: 10000
algorithm:
  kind: iqn
  torso: minatar
  width: 0.653
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 16
  quantile_embedding_dim: 64
  n_step: 3
  gamma: 0.99
  lr: 1.0e-4
  adam_eps: 3.125e-4
  batch_size: 32
  update_period: 4
  target_update_period: 4000
  min_replay: 5000
  epsilon_start: 1.0
  epsilon_end: 0.05
  epsilon_decay_steps: 100000
  epsilon_eval: 0.001
  reward_clip: null
  buffer_capacity: 100000
em:
  strategy: per_task
  steps_per_m_step: 50000
  eval_steps: 2000
  iterations: 5
  held_out_episodes: 10
  task_sampling: least_transitions
runtime:
  evaluators: 1
replay:
  persist: true
observe:
  checkpoint_every: 1
  plot_every: 10
