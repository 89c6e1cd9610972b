# The paper's Lunar Lander state-space study (table "State space selection via DM-FQE"),
# sized for CI and `make demo`: the whole study in a few minutes on 2 cores.
#
# The data replaces the paper's Double DQN checkpoints with gymnasium's heuristic lander at three
# noise levels, plus random episodes: the paper-scale study (state_space.yaml) trains DDQN online
# for 38 minutes, which a demo cannot. At this budget CQL learns to land from S_orig and S_more,
# and S_less (no position) hovers until the time limit: the ground truth puts it clearly last.
# FQE's estimates are too high (it extrapolates into states the data does not cover); the table
# shows them beside the rollouts. docs/results/lunarlander.md ("Quick demo, seed by seed") has the picks for seeds 0-9.
name: lunarlander-state-space-quick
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
  n_steps: 10000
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
    loss: squared                    # the paper-scale recipe (state_space.yaml): least squares, LayerNorm and a
    layer_norm: true                 # cosine learning rate; on seeds 0-4 it picks within noise as often as Huber,
    lr_schedule: cosine              # with less error (docs/results/lunarlander.md, "Quick demo, seed by seed")

ground_truth:
  episodes: 30
  n_envs: 15

runtime:
  max_workers: 2
  torch_threads: 1
