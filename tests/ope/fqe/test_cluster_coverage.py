"""The cluster bootstrap (``ope.bootstrap.cluster``) on episodes that come from a few people.

The coverage MDP of tests/mdp.py, logged by P = 6 participants of 30 episodes each. Participant p adds
its own offset b_p ~ N(0, SIGMA_B^2) to every reward it logs, as a person's skill shifts every score;
the estimand is the value for a *new* participant, E_b[J_b(pi)] = J(pi), exact by dynamic programming.
A dataset's six offsets do not average to 0, so its estimate is off by their mean times the expected
discounted length, an error that resampling episodes cannot see: the episode bootstrap's intervals
cover below nominal (11 of 20 at 90% when this was written; the test pins that they miss the band), the
cluster bootstrap's within the band of tests/ope/fqe/test_coverage.py (nominal - 3 binomial SE; 20 of 20),
without passing by being huge.
"""

import numpy as np
import pytest
import torch

from rlformulate.config.sections import FQEConfig
from tests.mdp import COVERAGE_MU, COVERAGE_TABLE, OneHotTablePolicy, logged_dataset, make_coverage_mdp

N_DATASETS, K, NOMINAL = 20, 5, 0.9
PARTICIPANTS, EPISODES_EACH, SIGMA_B = 6, 30, 1.5
BAND_LOW = NOMINAL - 3 * np.sqrt(NOMINAL * (1 - NOMINAL) / N_DATASETS)  # 0.70


def participant_data(mdp, d: int):
    data = mdp.log(COVERAGE_MU, PARTICIPANTS * EPISODES_EACH, seed=5000 + d)  # 180 episodes
    frame = data.frame.copy()
    frame["participant"] = frame["episode"] // EPISODES_EACH
    offsets = np.random.default_rng([d, 0xB]).normal(0.0, SIGMA_B, PARTICIPANTS)
    frame["r.task"] = frame["r.task"] + offsets[frame["participant"].to_numpy()]
    return logged_dataset(frame.to_dict("records"), mdp.features, mdp.n_actions, "participants")


def interval(data, cfg, seed: int, cluster: str | None):
    from rlformulate.config.sections import CandidateConfig
    from rlformulate.formulation.spaces import build_space, offline_observations, projection_indices
    from rlformulate.ope.bootstrap import bootstrap_ensemble_mean
    from rlformulate.ope.clusters import resampled_units, row_clusters
    from rlformulate.ope.fqe.fit import fit_fqe_ensemble
    from rlformulate.policies.wrappers import ProjectedPolicy

    space = build_space(CandidateConfig(name="S", features=data.schema.features["state"]), data.schema.features, 0)
    obs = offline_observations(space, data.frame, seed=0)
    policy = ProjectedPolicy(OneHotTablePolicy(COVERAGE_TABLE), projection_indices(space, space))
    clusters = row_clusters(data, cluster)
    fits = fit_fqe_ensemble(policy, obs, data, data.frame["r.task"].to_numpy(), cfg, 0.9, seed,
                            obs[data.initial_rows()], clusters)[2]
    return bootstrap_ensemble_mean(resampled_units(fits, data, clusters), 2000, NOMINAL, seed=seed)


@pytest.fixture(scope="module")
def runs():
    torch.set_num_threads(1)
    cfg = FQEConfig(n_steps=1000, n_steps_per_epoch=1000, learning_rate=1e-2, batch_size=128,
                    target_update_interval=20, hidden_units=[32], ensemble=K, lr_schedule="cosine")
    mdp = make_coverage_mdp()
    truth = mdp.value(np.eye(mdp.n_actions)[COVERAGE_TABLE])
    out = {"episode": [], "participant": []}
    for d in range(N_DATASETS):
        data = participant_data(mdp, d)
        out["episode"].append(interval(data, cfg, d, None))
        out["participant"].append(interval(data, cfg, d, "participant"))
    return truth, {k: np.array([(e.value, e.ci_low, e.ci_high) for e in v]) for k, v in out.items()}


def coverage(r: np.ndarray, truth: float) -> float:
    return float(np.mean((r[:, 1] <= truth) & (truth <= r[:, 2])))


@pytest.mark.slow
def test_the_cluster_bootstrap_covers_a_new_participants_value_and_the_episode_bootstrap_does_not(runs):
    truth, r = runs
    assert truth == pytest.approx(0.8077, abs=1e-4)  # offsets of mean 0: a new participant's value is J
    assert coverage(r["participant"], truth) >= BAND_LOW
    assert coverage(r["episode"], truth) < BAND_LOW
    # not by being huge
    spread = np.std(r["participant"][:, 0], ddof=1)
    assert np.mean(r["participant"][:, 2] - r["participant"][:, 1]) < 3 * 2 * 1.645 * spread
