"""Policies a study trains itself: CQL on a random fraction of the logged episodes, saved once.

The reward study's ``train:best`` / ``train:worst`` and the OPE-quality study's CQL agents are
the same thing: a d3rlpy DiscreteCQL fitted on the study's state space and reward, on whole
episodes drawn with a seed. The policy directory is keyed by everything that determines the
weights, so a rerun (or another study with the same data and settings) loads it instead.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import zlib
from pathlib import Path

import numpy as np

from rlformulate.config.sections import CandidateConfig, CQLConfig
from rlformulate.data.table import LoggedDataset, to_mdp_dataset
from rlformulate.files import contained
from rlformulate.fingerprint import cache_version, reuse_saved
from rlformulate.formulation.rewards import RewardFunction
from rlformulate.formulation.spaces import StateSpace, offline_observations
from rlformulate.policies.references import PolicyHandle, handle_from_policy_dir
from rlformulate.policies.wrappers import save_policy
from rlformulate.training.cql import fit_cql

LOG = logging.getLogger("rlformulate")


def episode_subset(dataset: LoggedDataset, fraction: float, seed: list[int]) -> np.ndarray:
    """Row mask of a random ``fraction`` of whole episodes (at least one), shape (N,) bool."""
    episodes = dataset.frame[dataset.schema.episode].to_numpy()
    ids = np.unique(episodes)
    k = max(1, int(round(fraction * len(ids))))
    chosen = np.random.default_rng(seed).choice(ids, size=k, replace=False)
    return np.isin(episodes, chosen)


def train_cql_policy(name: str, dataset: LoggedDataset, space: StateSpace, state_spec: CandidateConfig,
                     reward: RewardFunction, train_cfg: CQLConfig, data_fraction: float, gamma: float, seed: int,
                     study_dir: Path, label: str) -> PolicyHandle:
    """CQL for policy ``name`` on ``data_fraction`` of the episodes; the saved policy when it exists.

    The episodes are drawn from ``(seed, crc32(name))``, so each named policy sees its own subset
    and the same one on every run. ``label`` names the policy in logs and progress lines.
    """
    payload = {"dataset": dataset.fingerprint, "state": space.columns, "state_spec": state_spec.model_dump(),
               "reward": reward.weights, "train": train_cfg.model_dump(), "fraction": data_fraction,
               "gamma": gamma, "seed": seed, "version": cache_version()}
    key = hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:12]
    out = contained(study_dir, "policies", f"train-{name}-{key}")
    mask = episode_subset(dataset, data_fraction, [seed, zlib.crc32(name.encode())])
    source = {"train": train_cfg.model_dump(), "data_fraction": data_fraction,
              "episodes": int(dataset.frame.loc[mask, dataset.schema.episode].nunique()), "reward": reward.name}
    if not (out / "policy.d3").is_file() or not reuse_saved():
        sub = dataclasses.replace(dataset, frame=dataset.frame[mask].reset_index(drop=True))
        obs = offline_observations(space, dataset.frame, seed)[mask]
        LOG.info("policy %s: CQL %d steps on %d episodes (%.0f%% of the data)", label, train_cfg.n_steps,
                 source["episodes"], 100 * data_fraction)
        algo = fit_cql(to_mdp_dataset(obs, sub, reward.relabel(sub)), train_cfg, gamma, seed, label=f"{label} CQL")
        save_policy(algo, space, dataset.schema.action_size, out, dataset.schema.action_labels)  # as one unit
    return handle_from_policy_dir(f"train:{name}", "train", out, dataset.schema.action_size, source)
