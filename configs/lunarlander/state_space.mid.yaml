# The paper's Lunar Lander state-space study at mid scale, for seed sweeps
# (`rlformulate sweep configs/lunarlander/state_space.mid.yaml --seeds 0-9`): twice the quick
# demo's data, the paper's 2x256 networks, twice its CQL and more FQE steps, 50 rollouts per
# candidate. The data are the quick demo's kind (random, and gymnasium's heuristic lander at three
# noise levels; collected in seconds), so a sweep spends its time on the study itself. Only the
# top-level `seed` varies in a sweep: CQL, FQE, the derived noise features and the rollouts;
# the dataset (dataset.collect.seed) is shared. docs/results/lunarlander.md ("Ten seeds at mid scale") has the 10-seed table.
name: lunarlander-state-space-mid
kind: state_space
seed: 0
gamma: 0.99

dataset:
  source: lunarlander
  collect:
    seed: 0
    max_episode_steps: 1000
    behavior:                        # about 70k transitions
      - {policy: random, episodes: 80}
      - {policy: heuristic, epsilon: 0.05, episodes: 60}
      - {policy: heuristic, epsilon: 0.25, episodes: 60}
      - {policy: heuristic, epsilon: 0.7, episodes: 60}

candidates:
  - name: S_orig
    features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
  - name: S_more
    features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]
    derived:
      - {name: noise_0, transform: gaussian_noise, params: {std: 1.0}}
      - {name: noise_1, transform: gaussian_noise, params: {std: 1.0}}
  - name: S_less
    features: [vx, vy, angle, angular_velocity, left_leg, right_leg]

train:
  n_steps: 20000
  n_steps_per_epoch: 2000
  learning_rate: 3.0e-4
  batch_size: 256
  target_update_interval: 1000
  hidden_units: [256, 256]

ope:
  fqe:                               # 200 target updates (the quick demo's reason: fewer leave V(s0) rising)
    n_steps: 40000
    n_steps_per_epoch: 4000
    learning_rate: 3.0e-4
    batch_size: 256
    target_update_interval: 200
    hidden_units: [256, 256]

ground_truth:
  episodes: 50
  n_envs: 25

runtime:
  max_workers: 2
  torch_threads: 1
