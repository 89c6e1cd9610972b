# The MATB-II online study, CI-sized: 4 simulated participants (8 sessions) with 1-min blocks of the
# paper's schedule OL-UL-OL-NL-UL-NL-OL (84 decisions of 5 s per session), RLFT fine-tuned for 300 CQL
# steps after every block. The paper-scale study is configs/matb/online_eval.yaml.
#
# RL is the champion of the quick MATB state-space study; run it first, into the same output directory:
#   rlformulate run configs/matb/state_space.quick.yaml
#   rlformulate run configs/matb/online_eval.quick.yaml
name: matb-online-eval-quick
kind: online_eval
seed: 0
gamma: 0.99

dataset:  # the quick state-space study's data (collected once, reused by its fingerprint)
  source: matb
  collect:
    env: rlformulate/MATB-v0
    seed: 0
    participants: 9
    sessions_per_participant: 1
    epsilon: 0.2

participants:
  n: 4
  first_id: 1000

session:
  schedule: [OL, UL, OL, NL, UL, NL, OL]
  block_s: 60

agents:
  rl: models:/matb-state-space-quick-policy@champion
  rb: {threshold: 33.0, release: 3.0}
  finetune:
    n_steps: 300
    n_steps_per_epoch: 300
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
