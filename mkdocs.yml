site_name: rlformulate
site_description: Choose the state space and reward function of an RL problem from logged data, by offline RL and off-policy evaluation.
docs_dir: docs
site_dir: site
strict: true
validation:
  nav:
    omitted_files: warn
    not_found: warn
  links:
    not_found: warn
    unrecognized_links: warn

theme:
  name: material
  features:
    - navigation.sections
    - navigation.top
    - content.code.copy
    - search.highlight

markdown_extensions:
  - admonition
  - attr_list
  - tables
  - toc:
      permalink: true
  - pymdownx.superfences
  - pymdownx.highlight
  - pymdownx.inlinehilite

plugins:
  - search
  - mkdocstrings:
      default_handler: python
      handlers:
        python:
          paths: [src]
          options:
            docstring_style: google
            docstring_options:
              warn_missing_types: false  # many parameters are typed by annotation only, or described in prose
            show_source: false
            show_root_heading: true
            show_root_full_path: true
            heading_level: 2
            members_order: source
            filters: ["!^_"]
            show_submodules: false
            show_signature_annotations: true
            separate_signature: true

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - Concepts: concepts.md
  - "Tutorial: your own logged data": tutorial-own-data.md
  - Study kinds:
      - State space: studies/state-space.md
      - Reward: studies/reward.md
      - OPE quality: studies/ope-quality.md
      - Online evaluation: studies/online-eval.md
      - The MATB-II simulator: matb-simulator.md
  - Guides:
      - The command line: guides/command-line.md
      - Failures, retries and reruns: guides/failures.md
      - Scheduling and the team stack: guides/scheduling.md
      - "Dask: many machines": guides/dask.md
      - MLflow and its UI: guides/mlflow-ui.md
  - Results:
      - results/index.md
      - Lunar Lander: results/lunarlander.md
      - MATB-II: results/matb.md
      - "FQE: levers, cost, settings": results/fqe-trust.md
      - MATB-II calibration, constant by constant: matb-calibration.md
      - Benchmarks: results/benchmarks.md
      - Training performance: performance.md
  - Reference:
      - Config: reference/config.md
      - API:
          - reference/api/index.md
          - Study kinds: reference/api/studies.md
          - Data: reference/api/data.md
          - Formulation: reference/api/formulation.md
          - OPE: reference/api/ope.md
          - Evaluation: reference/api/evaluation.md
          - Policies: reference/api/policies.md
          - Training: reference/api/training.md
          - Tracking: reference/api/tracking.md
          - Environments: reference/api/envs.md
          - Flows and tasks: reference/api/flows.md
  - Architecture: architecture.md
  - Development: development.md
