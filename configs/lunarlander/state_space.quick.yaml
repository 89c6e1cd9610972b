# The paper's Lunar Lander state-space study (table "State space selection via DM-FQE"),
# sized for CI and `make demo`: the whole study in a few minutes on 2 cores.
# At this budget the policies are weak and FQE is far from converged; the printed table says
# how far OPE's pick is from the ground truth. The paper-scale study is state_space.yaml.
name: lunarlander-state-space-quick
kind: state_space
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
  n_steps: 4000
  n_steps_per_epoch: 1000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 1000

ope:
  fqe:
    n_steps: 4000
    n_steps_per_epoch: 1000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100

ground_truth:
  episodes: 10
  n_envs: 10

runtime:
  max_workers: 2
  torch_threads: 1
