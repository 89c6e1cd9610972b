# The paper's MATB-II online study (section "Online Evaluation", table "Individual task performance in
# NASA MATB-II"): 19 simulated participants, each with one 52.5-min session with the rule-based agent (RB)
# and one with either the RL agent or RLFT (random, balanced: 10 and 9), in random, balanced order.
# Each session runs the blocks OL-UL-OL-NL-UL-NL-OL, 7.5 min each (630 decisions of 5 s).
#
# RL is the best trained candidate of the paper-scale MATB state-space study; run it first, into the same
# output directory (its MLflow store holds the registered policy):
#   rlformulate run configs/matb/state_space.yaml
#   rlformulate run configs/matb/online_eval.yaml
# On the calibrated simulator that study's winner is its random baseline, which registers no @champion;
# @best-trained is its best trained candidate (the champion itself whenever a trained candidate wins).
# RLFT fine-tunes that agent with CQL after every block, on the same logged data (the dataset below is
# the state-space study's, so it is collected once) plus the session's own transitions.
name: matb-online-eval
kind: online_eval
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

participants:
  n: 19
  first_id: 1000

session:
  schedule: [OL, UL, OL, NL, UL, NL, OL]
  block_s: 450

agents:
  rl: models:/matb-state-space-policy@best-trained
  rb: {threshold: 33.0, release: 3.0}
  finetune:
    n_steps: 2000
    n_steps_per_epoch: 1000
  second: [RL, RLFT]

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

runtime:
  torch_threads: 1
