"""Prefect flows, one per study kind. ``runner(kind)`` gives the function that runs one."""

import importlib

# kind -> "module:function(config, output_dir, tracking_uri, artifact_root, parent_run_id) -> flow state"
RUNNERS = {
    "state_space": "flows.state_space:run_state_space_study",
    "reward": "flows.reward:run_reward_study",
    "ope_quality": "flows.ope_quality:run_ope_quality_study",
}


def runner(kind: str):
    module, _, attr = RUNNERS[kind].partition(":")
    return getattr(importlib.import_module(module), attr)
