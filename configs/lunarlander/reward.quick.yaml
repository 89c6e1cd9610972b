# The paper's Lunar Lander reward study (table "Reward function selection via DM-FQE"), sized for
# CI: the whole study in a few minutes on 2 cores (a tiny DDQN, heuristic and random episodes;
# the same `dataset.collect` block as ope_quality.quick.yaml, so a stored dataset is reused). At this budget FQE is far from converged;
# read the numbers as a smoke test of the method, not as the paper's result (that is reward.yaml).
name: lunarlander-reward-quick
kind: reward
seed: 0
gamma: 0.99

dataset:
  source: lunarlander
  collect:
    seed: 0
    max_episode_steps: 1000
    ddqn:
      n_steps: 3000
      n_steps_per_epoch: 1000
      update_start_step: 500
      explore_decay_steps: 2500
      target_update_interval: 500
      eval_interval_steps: 1000
      eval_episodes: 2
      avg_checkpoint_step: 1000
    behavior:
      - {policy: random, episodes: 20}
      - {policy: ddqn_avg, epsilon: 0.3, episodes: 3}
      - {policy: ddqn_best, epsilon: 0.1, episodes: 3}
      - {policy: heuristic, epsilon: 0.1, episodes: 25}
      - {policy: heuristic, epsilon: 0.3, episodes: 25}

state:                         # the paper used S_orig for the best and worst policies
  name: S_orig
  features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]

rewards:                       # FACTS.md "Lunar Lander reward, decomposed"
  - {name: f, weights: {state_shaping: 1.0, fuel: 1.0, terminal: 1.0}}    # the env's reward
  - {name: f_r1, weights: {terminal: 1.0}}
  - {name: f_r2, weights: {fuel: 1.0, terminal: 1.0}}
  - {name: f_r3, weights: {state_shaping: 1.0, terminal: 1.0}}

good: train:best               # CQL on S_orig with reward f, the `train` budget, all data
bad: train:worst               # CQL on S_orig with reward f, a tiny budget on 10% of the episodes
policies:
  worst: {train: {n_steps: 200, n_steps_per_epoch: 200}, data_fraction: 0.1}

train:
  n_steps: 4000
  n_steps_per_epoch: 1000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 1000

ope:
  fqe:
    n_steps: 3000
    n_steps_per_epoch: 1000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100
  bootstrap:
    n_resamples: 1000

separation:
  estimator: histogram
  n_bins: 10                   # about 76 initial states per distribution
  smoothing: 0.5

selection:
  metric: mean_difference      # the paper's rule; JS and KL are reported alongside

validation:                    # beyond the paper: does the most separating reward train the best policy?
  enabled: true
  train: {n_steps: 3000, n_steps_per_epoch: 1000}

ground_truth:                  # rollouts of pi+ and pi-, and of each validation agent
  episodes: 10
  n_envs: 10

runtime:
  max_workers: 2
  torch_threads: 1
