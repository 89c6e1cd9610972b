# The paper's Lunar Lander OPE table ("Off-Policy Evaluation performance on Lunar Lander"), redone
# and sized for CI: six policies with ground truth, every estimator with a bootstrap interval, and
# each estimator's quality (Spearman, Kendall, regret@1, MAE, MRE) against the DISCOUNTED ground
# truth. The data includes a tiny online DDQN, whose checkpoints are two of the six policies (the
# quick state-space study logs the heuristic lander instead, so the two no longer share a dataset).
# At this budget the DDQN checkpoints and CQL agents are weak and FQE is far from converged; read
# the numbers as a smoke test of the method. The paper-scale study is ope_quality.yaml.
name: lunarlander-ope-quality-quick
kind: ope_quality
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

state:                          # what FQE, the behaviour model and the CQL agents see
  name: S_orig
  features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]

policies:                       # the paper's six: Random, DDQN Avg./Best, CQL Worst/Avg./Best
  - {name: random, reference: random}
  - {name: ddqn_avg, reference: "checkpoint:ddqn_avg"}
  - {name: ddqn_best, reference: "checkpoint:ddqn_best"}
  # CQL on different amounts of data (whole episodes); at CI size the budgets differ too
  - {name: cql_worst, train: {data_fraction: 0.05, n_steps: 500, n_steps_per_epoch: 500}}
  - {name: cql_avg, train: {data_fraction: 0.3, n_steps: 2000, n_steps_per_epoch: 1000}}
  - {name: cql_best, train: {data_fraction: 1.0}}

train:                          # CQL settings of the trained policies (overridden per policy above)
  n_steps: 4000
  n_steps_per_epoch: 1000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 1000

ope:
  estimators: [dm, is, pdis, wis, wpdis, dr, wdr]
  epsilon: 0.05                 # IS-family target policies are 0.05-soft; dm values the greedy policy
  clip: null                    # no importance-weight truncation
  behavior:
    source: auto                # the collector logs behavior_prob, so the logged propensities are used
  fqe:
    n_steps: 4000
    n_steps_per_epoch: 1000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100
  bootstrap:
    n_resamples: 1000           # resamples of whole episodes
    confidence: 0.95

selection:
  rule: argmax                  # or lower_bound: the largest lower confidence bound
  estimator: dm

ground_truth:
  episodes: 10
  n_envs: 10

runtime:
  max_workers: 2
  torch_threads: 1
