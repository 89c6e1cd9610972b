# Deployments of rlformulate's studies, one per shipped paper-scale config (plus the quick
# Lunar Lander study, for a smoke run of a new stack). Apply them to a Prefect server with
#
#   prefect work-pool create rlformulate --type process     # once per server
#   prefect --no-prompt deploy --all                         # from the repository root
#
# and run them with a worker: `prefect worker start --pool rlformulate`. Each deployment runs
# flows/scheduled.py:scheduled_study with a config path, `--set`-style overrides, an output
# directory and a tracking URI (null: $MLFLOW_TRACKING_URI on the worker, else the embedded
# SQLite store under the output directory). Finished candidates are reused by their keys, so a
# nightly run on unchanged data retrains nothing; see docs/guides/scheduling.md.
#
# Paths are relative to the working directory of the run. There is no `pull` section: Prefect
# then sets the working directory to the one `prefect deploy` ran in (the repository root here,
# /app in the project image), so deploy from where the worker finds the configs.
name: rlformulate
prefect-version: 3.9.4

build: null
push: null

definitions:
  work_pool: &work_pool
    name: rlformulate
    work_queue_name: default
  output: &output
    output_dir: outputs
    tracking_uri: null

deployments:
  - name: lunarlander-state-space
    description: The paper's Lunar Lander state-space study (S_orig, S_more, S_less), nightly.
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/state_space.yaml, overrides: [], <<: *output}
    concurrency_limit: 1  # two runs of one study never write it at once
    schedules:
      - cron: "0 2 * * *"  # 02:00 UTC every night; on unchanged data nothing is retrained
        timezone: UTC
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, state_space]

  - name: lunarlander-state-space-mid
    description: The Lunar Lander state-space study at mid scale (one seed; `rlformulate sweep` runs ten).
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/state_space.mid.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # not active by default
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, state_space]

  - name: lunarlander-state-space-search
    description: The Lunar Lander state-space search, 31 candidates from five feature groups, by successive halving.
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/state_space.search.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # not active by default
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, state_space, search]

  - name: lunarlander-reward
    description: The paper's Lunar Lander reward study (f, f_r1, f_r2, f_r3).
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/reward.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # weekly, Sunday 03:00 UTC; not active by default (the first run trains for about an hour)
    #   - cron: "0 3 * * 0"
    #     timezone: UTC
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, reward]

  - name: lunarlander-ope-quality
    description: The paper's Lunar Lander OPE table, every estimator against the ground truth.
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/ope_quality.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # weekly, Sunday 04:00 UTC; not active by default
    #   - cron: "0 4 * * 0"
    #     timezone: UTC
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, ope_quality]

  - name: matb-state-space
    description: The paper's MATB-II state-space study (six candidates over task / physio / wl, and random).
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/matb/state_space.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # nightly 01:00 UTC, for a study on the previous day's sessions; not active by default
    #   - cron: "0 1 * * *"
    #     timezone: UTC
    work_pool: *work_pool
    tags: [rlformulate, matb, state_space]

  - name: matb-state-space-search
    description: The MATB-II state-space search, 63 candidates from six feature groups, by successive halving.
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/matb/state_space.search.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # not active by default
    work_pool: *work_pool
    tags: [rlformulate, matb, state_space, search]

  - name: matb-reward
    description: The paper's MATB-II reward study (r1, r2, r3).
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/matb/reward.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    # schedules:  # weekly, Sunday 05:00 UTC; not active by default
    #   - cron: "0 5 * * 0"
    #     timezone: UTC
    work_pool: *work_pool
    tags: [rlformulate, matb, reward]

  - name: matb-online-eval
    description: The paper's MATB-II online study (RB vs RL vs RLFT, 19 simulated participants); needs the matb-state-space champion.
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/matb/online_eval.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    work_pool: *work_pool
    tags: [rlformulate, matb, online_eval]

  - name: lunarlander-state-space-quick
    description: The quick Lunar Lander study of `make demo`, for a smoke run of a stack (no schedule).
    entrypoint: flows/scheduled.py:scheduled_study
    parameters: {config: configs/lunarlander/state_space.quick.yaml, overrides: [], <<: *output}
    concurrency_limit: 1
    work_pool: *work_pool
    tags: [rlformulate, lunarlander, state_space, quick]
