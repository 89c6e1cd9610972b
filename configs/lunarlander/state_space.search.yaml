# Successive halving over 31 candidate state spaces of Lunar Lander (issue 35): five feature groups
# (position, velocity, angle, legs, two noise features), every non-empty combination of them.
# Each candidate trains 2,000 CQL steps and is scored with FQE; Optuna's SuccessiveHalvingPruner keeps
# the top third, which trains on from its checkpoint to 6,000 steps, is scored again, and the top third of
# those trains to 18,000 (the exhaustive search's budget: --set search.strategy=exhaustive trains all 31
# to 18,000). bench/search_halving.py puts the two side by side. Data as in state_space.quick.yaml.
name: lunarlander-state-space-search
kind: state_space
seed: 0
gamma: 0.99

dataset:
  source: lunarlander
  collect:
    seed: 0
    max_episode_steps: 1000
    behavior:                        # about 36k transitions, collected in seconds
      - {policy: random, episodes: 40}
      - {policy: heuristic, epsilon: 0.05, episodes: 30}
      - {policy: heuristic, epsilon: 0.25, episodes: 30}
      - {policy: heuristic, epsilon: 0.7, episodes: 30}

candidates:
  from_groups: all_combinations
  groups:
    position: {features: [x, y]}
    velocity: {features: [vx, vy]}
    angle: {features: [angle, angular_velocity]}
    legs: {features: [left_leg, right_leg]}
    noise:
      derived:
        - {name: noise_0, transform: gaussian_noise, params: {std: 1.0}}
        - {name: noise_1, transform: gaussian_noise, params: {std: 1.0}}

search:
  strategy: successive_halving
  min_steps: 2000
  max_steps: 18000
  reduction_factor: 3

train:
  n_steps: 18000
  n_steps_per_epoch: 2000
  learning_rate: 3.0e-4
  batch_size: 256
  target_update_interval: 1000
  hidden_units: [128, 128]

ope:
  fqe:                               # 150 target updates: with gamma 0.99 fewer leave V(s0) rising
    n_steps: 30000
    n_steps_per_epoch: 3000
    learning_rate: 3.0e-4
    batch_size: 256
    target_update_interval: 200
    hidden_units: [128, 128]

ground_truth:
  episodes: 30
  n_envs: 15

runtime:
  max_workers: 2
  torch_threads: 1
