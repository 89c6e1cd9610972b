# The paper's Lunar Lander state-space study at paper scale (table "State space selection via
# DM-FQE"): Double DQN behaviour policies (random, avg, best), CQL per candidate, FQE on the
# union space S_orig ∪ S_more ∪ S_less, ground truth from greedy rollouts.
# Runtime on 2 cores: see docs/results/lunarlander.md ("Paper scale").
name: lunarlander-state-space
kind: state_space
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

candidates:
  - name: S_orig
    features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
  - name: S_more                 # two zero-mean Gaussian noise variables added
    features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
    derived:
      - {name: noise_0, transform: gaussian_noise, params: {std: 1.0}}
      - {name: noise_1, transform: gaussian_noise, params: {std: 1.0}}
  - name: S_less                 # position (x, y) omitted
    features: [vx, vy, angle, angular_velocity, left_leg, right_leg]

train:
  n_steps: 80000
  n_steps_per_epoch: 5000
  learning_rate: 5.0e-5
  batch_size: 128
  alpha: 1.0
  target_update_interval: 2000

ope:
  fqe:
    n_steps: 80000
    n_steps_per_epoch: 5000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100
    # Least squares, LayerNorm and a cosine learning rate, one fit: on this config's data FQE ranks the three
    # candidates as the truth does and every fit passes the convergence check (d3rlpy's Huber: S_orig last,
    # two fits flagged); on the paper's six policies Spearman 0.943, MRE 19.9% (Huber: 0.771, 139.7%).
    # docs/results/fqe-trust.md, "A cosine learning-rate schedule".
    loss: squared
    layer_norm: true
    lr_schedule: cosine
  bootstrap:
    n_resamples: 2000
    confidence: 0.95

ground_truth:
  episodes: 50
  n_envs: 10

runtime:
  max_workers: 2
  torch_threads: 1
