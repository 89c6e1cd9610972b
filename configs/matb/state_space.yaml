# The paper's MATB-II state-space study (table "State Space Selection via DM-FQE ... NASA MATB-II"):
# six candidate state spaces over the feature groups task / physio / wl, plus a random policy,
# with reward r3 = p*r1 + q*r2 (p = q = 1; weights from rlformulate.envs.matb.r3_weights).
# Data: the paper's rule-based automation agent with epsilon = 0.2 exploration, 9 simulated
# participants x 3 session(s) of OL-UL-OL-NL-UL-NL-OL (7.5-min blocks, 5 s decisions).
# Ground truth: rollouts in the simulator with new simulated participants.
name: matb-state-space
kind: state_space
seed: 0
gamma: 0.99

dataset:
  source: matb
  collect:
    env: rlformulate/MATB-v0
    seed: 0
    participants: 9
    sessions_per_participant: 3
    epsilon: 0.2

candidates:
  - {name: S_task+physio+wl, groups: [task, physio, wl]}
  - {name: S_task+physio, groups: [task, physio]}
  - {name: S_task+wl, groups: [task, wl]}
  - {name: S_task, groups: [task]}
  - {name: S_physio, groups: [physio]}
  - {name: S_wl, groups: [wl]}
  - {name: random, policy: random}

reward:
  name: r3
  weights:
    sysmon_gauges_out: 0.15
    sysmon_lights_out: 0.15
    track_error: 0.007
    resman_out_of_range: 0.0015
    comm_timeout: 1.0
    human_idle: 0.2
    automation_on: 0.1       # g: an automated second costs 0.1 ...
    sysmon_fixes: 0.5
    track_bonus: 0.007
    resman_in_range: 0.4
    comm_ok: 0.5
    human_active: 0.1
    no_automation: 0.5       # m: ... and a manual second earns 0.5: automation must save 0.6/s (issue 33)

train:
  n_steps: 40000
  n_steps_per_epoch: 5000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 2000

ope:
  fqe:                               # the Lunar Lander recipe (least squares, LayerNorm, cosine), 10x the learning
    n_steps: 40000                   # rate and twice the target updates: chosen on S_task alone, it takes the mean
    n_steps_per_epoch: 5000          # relative error over the seven candidates from 31.9% to 21.7% and Spearman from
    learning_rate: 1.0e-3            # 0.21 to 0.89 (docs/results/fqe-trust.md, "MATB at paper scale"); FQE is still
    batch_size: 128                  # about 20% low, and some fits still move by 5-7% over their last 3 epochs
    target_update_interval: 50
    loss: squared
    layer_norm: true
    lr_schedule: cosine

ground_truth:
  env: rlformulate/MATB-v0
  episodes: 76
  n_envs: 9

runtime:
  torch_threads: 1
