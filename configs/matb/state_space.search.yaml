# Successive halving over 63 candidate state spaces of MATB-II (issue 35): six finer feature groups, each
# MATB task's own features (with whether the operator is engaged in it and whether automation runs it),
# physiology, and workload (with the operator's idleness), every non-empty combination of them. Rungs of
# 1,000, 3,000 and 9,000 CQL steps; Optuna's SuccessiveHalvingPruner keeps the top third at each.
# Data, reward and ground truth as in state_space.quick.yaml.
name: matb-state-space-search
kind: state_space
seed: 0
gamma: 0.99

dataset:
  source: matb
  collect:
    env: rlformulate/MATB-v0
    seed: 0
    participants: 9
    sessions_per_participant: 1
    epsilon: 0.2

candidates:
  from_groups: all_combinations
  groups:
    sysmon: {features: [sysmon_gauges_out, sysmon_lights_out, sysmon_oldest_failure_s, sysmon_hits, sysmon_misses,
                        sysmon_false_alarms, engaged_sysmon, auto_sysmon]}
    tracking: {features: [track_error_px, track_in_target, track_cursor_x_px, track_cursor_y_px,
                          track_target_radius_px, engaged_tracking, auto_tracking]}
    resman: {features: [tank_a, tank_b, tank_c, tank_d, resman_tanks_out, resman_pumps_on, resman_pumps_failed,
                        engaged_resman, auto_resman]}
    comm: {features: [comm_prompt_pending, comm_prompt_elapsed_s, comm_audio_playing, comm_radio_ok, comm_freq_ok,
                      comm_timeouts, engaged_comm, auto_comm]}
    physio: {features: [hr_mean, hr_sd, hr_slope, hrv_mean, hrv_sd, hrv_slope, resp_mean, resp_sd, resp_slope,
                        posture_mean, posture_sd, posture_slope, pitch_mean, pitch_sd, pitch_slope, intensity_mean,
                        intensity_sd, intensity_slope, noise_mean, noise_sd, noise_slope]}
    wl: {features: [wl_cognitive, wl_physical, wl_speech, wl_visual, wl_auditory, wl_overall, human_idle]}

search:
  strategy: successive_halving
  min_steps: 1000
  max_steps: 9000
  reduction_factor: 3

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
  n_steps: 9000
  n_steps_per_epoch: 1000
  learning_rate: 5.0e-5
  batch_size: 128
  target_update_interval: 1000

ope:
  fqe:
    n_steps: 2000
    n_steps_per_epoch: 1000
    learning_rate: 1.0e-4
    batch_size: 128
    target_update_interval: 100

ground_truth:
  env: rlformulate/MATB-v0
  episodes: 6
  n_envs: 6

runtime:
  torch_threads: 1
