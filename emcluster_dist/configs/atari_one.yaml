# One real ALE game learned through the whole Atari path (emulator frames, max-pooling over the
# skipped frames, resizing, 4-frame stacks rebuilt by the frame replay at sampling time, sticky
# actions, 108k-frame episodes), sized to fit one session of these 2 CPU cores: `make results-atari`
# (docs/results.md, "One Atari game"). Road Runner, because Dopamine's published IQN is far above
# random play within the frames this machine can afford (baselines/atari/data/roadrunner.json in
# google/dopamine, mean of 5 seeds: 300.6 over its first 1M frames of training episodes, 6,793.4
# over the second; random play 11.5): a greedy score that learning has moved is told apart from
# random play in a few episodes. Boxing and Freeway are near random over the first 1M frames in the
# same file (0.2 and 0.8), Breakout barely above it (4.1 against 1.7).
#
# One policy on one game (EM with n = 1: SP and PPT are the same run here), the atari12 IQN
# settings (Dopamine's: n-step 3, lr 5e-5, Adam eps 3.125e-4, an update every 4 agent steps, target
# copy every 8,000, first update after 20,000, epsilon 1 -> 0.01 over 250,000 agent steps) but for
# N = N' = 8 quantile samples in the loss instead of 64: N sets the update's cost (`emcluster bench
# atari atari_one`, 2026-12-25, a 2-vCPU AMD EPYC with AVX2 only: 5.45 updates/s at 8, 4.38 at 16,
# 2.94 at 32, 1.31 at 64 on one core, 4.15x from 64 to 8), and MinAtar's IQN learned at 8
# (docs/deviations.md). At 5.45 updates/s a learner makes 22 agent steps/s (87 frames/s), so 600k
# frames take about 1.9 hours: the budget that fits one session, with the greedy E-steps (about 90 s
# each at the evaluator's 460 frames/s). T_M = 25,000 agent steps (100,000 frames): the greedy
# E-step after each M-step is the learning curve, 6 iterations = 150,000 agent steps = 600k frames;
# each E-step plays whole episodes until 10,000 steps, and the held-out score at the end plays as
# many on fresh start states. The replay holds every transition of the run (150,000).
name: atari_one
seed: 0
tasks:
  kind: atari
  games: [RoadRunner]
  sticky_actions: 0.25
  frame_skip: 4
  screen_size: 84
  frame_stack: 4
  max_episode_steps: 27000
algorithm:
  kind: iqn
  num_tau_samples: 8
  num_tau_prime_samples: 8
  num_quantile_samples: 32
  kappa: 1.0
  n_step: 3
  gamma: 0.99
  lr: 5.0e-5
  adam_eps: 3.125e-4
  batch_size: 32
  update_period: 4
  target_update_period: 8000
  min_replay: 20000
  epsilon_start: 1.0
  epsilon_end: 0.01
  epsilon_decay_steps: 250000
  epsilon_eval: 0.001
  reward_clip: 1.0
  buffer_capacity: 150000
em:
  strategy: em
  n_policies: 1
  steps_per_m_step: 25000
  eval_steps: 10000
  iterations: 6
runtime:
  evaluators: 1
  collectors: 1
  collector_sync_steps: 1000
replay:
  segment_rows: 10000
