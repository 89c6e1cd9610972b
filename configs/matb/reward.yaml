# The paper's MATB-II reward study (table "Reward function selection via DM-FQE ... NASA-MATB-II"):
# r1 (penalties, the paper's a-g), r2 (rewards, h-m) and r3 = p*r1 + q*r2 with p = q = 1, all weighted
# sums of the simulator's logged reward components (weights: rlformulate.envs.matb.R1_WEIGHTS / R2_WEIGHTS).
# As in the paper, the good policy is a CQL agent on S_task+physio+wl and the bad one is uniform random
# automation (issue 33: with OpenMATB's automation and automation's costs, random is below the rule-based
# agent in truth; until then random was the best policy of all and the bad one here was constant:0).
name: matb-reward
kind: reward
seed: 0
gamma: 0.99

dataset:                       # the same block as configs/matb/state_space.yaml: the stored data is reused
  source: matb
  collect:
    env: rlformulate/MATB-v0
    seed: 0
    participants: 9
    sessions_per_participant: 3
    epsilon: 0.2

state:
  name: S_task+physio+wl
  groups: [task, physio, wl]

# g (automation_on) = 0.1 per automated second, m (no_automation) = 0.5 per manual second: automation must
# save 0.6 per second to pay, about what automating one task in overload saves (rlformulate.envs.matb.rewards).
rewards:
  - {name: r1, weights: {sysmon_gauges_out: 0.15, sysmon_lights_out: 0.15, track_error: 0.007, resman_out_of_range: 0.0015, comm_timeout: 1.0, human_idle: 0.2, automation_on: 0.1}}
  - {name: r2, weights: {sysmon_fixes: 0.5, track_bonus: 0.007, resman_in_range: 0.4, comm_ok: 0.5, human_active: 0.1, no_automation: 0.5}}
  - {name: r3, weights: {sysmon_gauges_out: 0.15, sysmon_lights_out: 0.15, track_error: 0.007, resman_out_of_range: 0.0015, comm_timeout: 1.0, human_idle: 0.2, automation_on: 0.1, sysmon_fixes: 0.5, track_bonus: 0.007, resman_in_range: 0.4, comm_ok: 0.5, human_active: 0.1, no_automation: 0.5}}

good: train:best               # CQL on S_task+physio+wl with reward r3, the `train` budget
policy_reward: {name: r3, weights: {sysmon_gauges_out: 0.15, sysmon_lights_out: 0.15, track_error: 0.007, resman_out_of_range: 0.0015, comm_timeout: 1.0, human_idle: 0.2, automation_on: 0.1, sysmon_fixes: 0.5, track_bonus: 0.007, resman_in_range: 0.4, comm_ok: 0.5, human_active: 0.1, no_automation: 0.5}}   # what train:best learns from (the default, every component at weight 1, is not r3)
bad: random                   # the paper's bad policy: uniform random automation

train:
  n_steps: 40000
  n_steps_per_epoch: 5000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 2000

ope:
  fqe:                           # the state-space study's FQE (configs/matb/state_space.yaml): the same fit of
    n_steps: 40000               # pi+ under r3 gives the same value in both studies
    n_steps_per_epoch: 5000
    learning_rate: 1.0e-3
    batch_size: 128
    target_update_interval: 50
    loss: squared
    layer_norm: true
    lr_schedule: cosine

separation:
  estimator: histogram
  n_bins: 8
  smoothing: 0.5

selection:
  metric: mean_difference

ground_truth:
  env: rlformulate/MATB-v0
  episodes: 27
  n_envs: 9

runtime:
  torch_threads: 1
