# The paper's Lunar Lander OPE table ("Off-Policy Evaluation performance on Lunar Lander") at paper
# scale, redone with every estimator, bootstrap intervals over episodes, and each estimator's quality
# against the DISCOUNTED ground truth (the paper compared against undiscounted returns; both are
# printed). Same `dataset.collect` block as state_space.yaml, so its stored dataset is reused.
# The CQL agents differ only in the amount of data they see, as in the paper.
name: lunarlander-ope-quality
kind: ope_quality
seed: 0
gamma: 0.99

dataset:
  source: lunarlander
  collect:
    seed: 0
    max_episode_steps: 1000
    ddqn:                      # the paper: gamma 0.99, lr 5e-5, batch 128, soft target tau 0.01, 2x256 ReLU
      n_steps: 300000               # the paper: "over 1000 episodes"; 300k steps is about that many
      n_steps_per_epoch: 10000
      learning_rate: 5.0e-5
      batch_size: 128
      gamma: 0.99
      hidden_units: [256, 256]
      target_tau: 0.01              # the paper's soft target updates (trainer: fast, the default)
      target_update_interval: 500   # unused with target_tau; hard copies every 500 steps hovered (docs/results/lunarlander.md)
      # Not in the paper, so chosen here: one gradient step per env step (d3rlpy's fit_online
      # default), d3rlpy's Huber TD loss and default (not Gaussian) initialisation, every
      # transition kept, epsilon 1 -> 0.05 over the first third, 4 envs in lockstep.
      buffer_size: 300000
      update_start_step: 1000
      explore_start: 1.0
      explore_end: 0.05
      explore_decay_steps: 100000
      eval_interval_steps: 10000    # 30 greedy evaluations, each on the same 20 seeded episodes;
      eval_episodes: 20             # the best is re-evaluated on 20 fresh ones (collect.json: holdout_*)
      avg_checkpoint_step: 30000    # the paper's "Avg." model came early in training (episode 100)
    behavior:
      - {policy: random, episodes: 100}
      - {policy: ddqn_avg, epsilon: 0.1, episodes: 150}
      - {policy: ddqn_best, epsilon: 0.1, episodes: 300}

state:
  name: S_orig
  features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]

policies:                       # the paper's six: Random, DDQN Avg./Best, CQL Worst/Avg./Best
  - {name: random, reference: random}
  - {name: ddqn_avg, reference: "checkpoint:ddqn_avg"}
  - {name: ddqn_best, reference: "checkpoint:ddqn_best"}
  - {name: cql_worst, train: {data_fraction: 0.02}}   # about 11 of the 550 logged episodes
  - {name: cql_avg, train: {data_fraction: 0.2}}
  - {name: cql_best, train: {data_fraction: 1.0}}

train:
  n_steps: 80000
  n_steps_per_epoch: 5000
  learning_rate: 5.0e-5
  batch_size: 128
  alpha: 1.0
  target_update_interval: 2000

ope:
  estimators: [dm, is, pdis, wis, wpdis, dr, wdr]
  epsilon: 0.05
  clip: null
  behavior:
    source: auto
  fqe:
    n_steps: 80000
    n_steps_per_epoch: 5000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100
    # Least squares with LayerNorm, five bootstrap fits batched: on this config's data FQE's Spearman 1.000,
    # regret@1 0, MRE 21.5%, 5 of 6 intervals (Huber alone: 0.771, 139.7%, 1 of 6; least squares alone
    # diverges). docs/results/fqe-trust.md, "LayerNorm in FQE's Q-network".
    loss: squared
    layer_norm: true
    ensemble: 5
  bootstrap:
    n_resamples: 2000
    confidence: 0.95

selection:
  rule: argmax
  estimator: dm

ground_truth:
  episodes: 50
  n_envs: 10

runtime:
  max_workers: 2
  torch_threads: 1
