"""The OPE-quality study's library pieces: config rules, the DM path against DP, estimator errors, the summary."""

from pathlib import Path

import numpy as np
import pytest

from rlformulate import ConfigError, load_config
from rlformulate.config.sections import FQEConfig
from rlformulate.ope.episodes import EpisodeBatch
from rlformulate.ope.fqe.fit import fit_fqe, initial_state_values
from rlformulate.ope.fqe.qmodel import FQEQModel
from rlformulate.policies.references import PolicyHandle
from rlformulate.policies.wrappers import ProjectedPolicy
from rlformulate.studies.ope_quality.evaluate import (
    UniformPolicy,
    _CachedQ,
    episode_batch,
    estimate_all,
    target_policies,
)
from rlformulate.studies.ope_quality.results import quality_summary
from tests.policies.test_wrappers import GAMMA, TablePolicy, dp_value, logged_chain

ROOT = Path(__file__).resolve().parents[3]
QUICK = ROOT / "configs/lunarlander/ope_quality.quick.yaml"


def quick(*overrides):
    return load_config(QUICK, list(overrides))


def test_quick_config_declares_the_papers_six_policies_and_every_estimator():
    cfg = quick()
    assert [p.name for p in cfg.policies] == ["random", "ddqn_avg", "ddqn_best", "cql_worst", "cql_avg", "cql_best"]
    assert cfg.ope.estimators == ["dm", "is", "pdis", "wis", "wpdis", "dr", "wdr"]
    worst = cfg.policy("cql_worst").train
    assert worst.data_fraction == 0.05 and cfg.train_for("cql_worst").n_steps == 500
    assert cfg.train_for("cql_best") == cfg.train  # no overrides: the study's `train`


@pytest.mark.parametrize("override, expect", [
    ("policies.0={name: random}", "give exactly one of `reference` or `train`"),
    ("policies.0={name: r, reference: random, train: {}}", "give exactly one of `reference` or `train`"),
    ("policies.0={name: r, reference: 'train:best'}", "use `train:` settings"),
    ("policies.0={name: r, reference: best}", "unknown form"),
    ("policies.1.name=random", "duplicate policy name 'random'"),
    ("policies.3.train.n_stepz=5", "policies[3].train.n_stepz"),
    ("policies.3.train.n_steps_per_epoch=9999", "n_steps_per_epoch must be <= n_steps"),
    ("ope.estimators=[dm, fqe]", "unknown estimator 'fqe'"),
    ("selection.estimator=wdr", "'wdr' is not in ope.estimators"),
    ("state.policy=random", "state.policy: does not apply"),
])
def test_bad_config_names_the_field(override, expect):
    extra = ["ope.estimators=[dm, is]"] if override.startswith("selection") else []
    with pytest.raises(ConfigError) as err:
        quick(*extra, override)
    assert expect in str(err.value)


def _cfg(**ope):
    sets = [f"ope.{k}={v}" for k, v in ope.items()]
    first = ope["estimators"].strip("[]").split(",")[0]
    return quick("gamma=0.9", "ope.bootstrap.n_resamples=200", f"selection.estimator={first}", *sets)


def test_quality_pipelines_dm_matches_dynamic_programming():
    """FQE comes close to the DP value, and the pipeline's dm is exactly FQE's mean V(s0) of the greedy policy."""
    dataset = logged_chain()
    obs = dataset.frame[["s0", "s1", "s2"]].to_numpy(np.float32)
    rewards = dataset.frame["r.task"].to_numpy()
    policy = ProjectedPolicy(TablePolicy(), np.arange(3))
    fqe_cfg = FQEConfig(n_steps=3000, n_steps_per_epoch=1500, learning_rate=1e-3, batch_size=64,
                        target_update_interval=100, hidden_units=[64, 64])
    from rlformulate.data.table import to_mdp_dataset

    init = obs[dataset.initial_rows()]
    fqe, _ = fit_fqe(policy, to_mdp_dataset(obs, dataset, rewards), fqe_cfg, GAMMA, seed=0, initial_observations=init)
    cfg = _cfg(estimators="[dm]")
    batch = episode_batch(dataset, obs, rewards, dataset.frame["behavior_prob"].to_numpy())
    handle = PolicyHandle("table", "study", None, ("s0", "s1", "s2"), 2)
    greedy, soft = target_policies(handle, policy, 2, cfg.ope.epsilon)
    ope, errors = estimate_all(cfg, batch, greedy, soft, _CachedQ(FQEQModel(fqe, 2)))
    assert errors == {} and list(ope) == ["dm"] and "ess" not in ope["dm"]
    assert ope["dm"]["value"] == pytest.approx(initial_state_values(fqe, init).mean(), rel=1e-6)
    assert dp_value() == pytest.approx(4.5)
    assert ope["dm"]["value"] == pytest.approx(dp_value(), rel=0.08)
    assert ope["dm"]["ci_low"] <= ope["dm"]["value"] <= ope["dm"]["ci_high"]


def _batch(mu: float, n_episodes: int = 4, length: int = 3) -> EpisodeBatch:
    n = n_episodes * length
    return EpisodeBatch.from_arrays(np.zeros((n, 1)), np.zeros(n, int), np.ones(n), np.full(n, mu), np.zeros(n, bool),
                                    np.repeat(np.arange(n_episodes), length), 2)


def test_estimate_all_shares_the_ess_and_reports_overflow_as_an_error():
    cfg = _cfg(estimators="[is, pdis, wis]")
    uniform = UniformPolicy(2)
    # uniform target, uniform behaviour: every weight is 1, ESS is the number of episodes, IS is the mean return
    ope, errors = estimate_all(cfg, _batch(0.5), uniform, uniform, None)
    assert errors == {} and list(ope) == ["is", "pdis", "wis"]
    for d in ope.values():
        assert d["ess"] == pytest.approx(4.0) and d["max_weight"] == pytest.approx(1.0)
        assert d["value"] == pytest.approx(1 + 0.9 + 0.81)  # every episode returns 1 + gamma + gamma^2
    # mu = 1e-200 for the logged action: weights (0.5 / 1e-200)^t overflow float64
    ope, errors = estimate_all(cfg, _batch(1e-200), uniform, uniform, None)
    assert ope == {} and set(errors) == {"is", "pdis", "wis"} and "clip" in errors["is"]
    ope, errors = estimate_all(_cfg(estimators="[is]", clip=100.0), _batch(1e-200), uniform, uniform, None)
    assert errors == {} and ope["is"]["max_weight"] == pytest.approx(100.0)


def _entry(name, gt, dm, dm_low, status="finished", **more):
    return {"name": name, "status": status, "ope": {"dm": {"value": dm, "ci_low": dm_low, "ci_high": dm + 1}, **more},
            "ground_truth": {"discounted_mean": gt, "return_mean": 10 * gt} if gt is not None else None}


def test_quality_summary_over_finished_policies_with_ground_truth():
    entries = [
        _entry("a", 10.0, 12.0, 11.0, is_={}),
        _entry("b", 20.0, 15.0, 5.0),
        _entry("c", 30.0, 14.0, 13.0),
        _entry("d", 99.0, 99.0, 99.0, status="failed"),
        _entry("e", None, 50.0, 49.0),  # no ground truth: not scored
    ]
    entries[0]["ope"]["is"] = {"value": 1.0, "ci_low": 0.0, "ci_high": 2.0}
    q = quality_summary(entries, ["dm", "is", "wdr"], relative_error_floor=1.0)
    assert set(q) == {"dm", "is"}  # wdr has no estimate anywhere
    dm = q["dm"]
    assert dm["n_policies"] == 3 and dm["top_pick"] == "b" and dm["true_best"] == "c"
    assert dm["regret_at_1"] == pytest.approx(10.0)
    assert dm["spearman"] == pytest.approx(0.5) and dm["kendall"] == pytest.approx(1 / 3)
    assert dm["mean_abs_error"] == pytest.approx((2 + 5 + 16) / 3)
    assert dm["mean_rel_error"] == pytest.approx((2 / 10 + 5 / 20 + 16 / 30) / 3)
    assert dm["top_pick_lower_bound"] == "c" and dm["regret_at_1_lower_bound"] == 0.0
    assert q["is"]["n_policies"] == 1 and q["is"]["spearman"] is None and q["is"]["mean_abs_error"] == 9.0


def test_the_is_family_is_graded_against_the_epsilon_soft_truth_and_dm_against_the_greedy_one():
    def e(name, dm, is_, greedy, soft):
        return {"name": name, "status": "finished", "ope": {"dm": {"value": dm, "ci_low": dm}, "is": {"value": is_, "ci_low": is_}},
                "ground_truth": {"discounted_mean": greedy}, "ground_truth_soft": {"discounted_mean": soft}}

    entries = [e("a", 10.0, 4.0, 10.0, 5.0), e("b", 20.0, 9.0, 20.0, 8.0)]
    q = quality_summary(entries, ["dm", "is"])
    assert q["dm"]["mean_abs_error"] == 0.0 and q["dm"]["against"] == "ground_truth.discounted_mean"
    assert q["is"]["mean_abs_error"] == pytest.approx(1.0) and q["is"]["against"] == "ground_truth_soft.discounted_mean"


def test_behavior_probabilities_logged_or_cross_fitted_with_out_of_fold_log_loss(tmp_path):
    from rlformulate.studies.ope_quality import prepare_behavior

    dataset = logged_chain(n_episodes=120)  # uniform behaviour over 2 actions: mu = 0.5 everywhere
    logged = prepare_behavior(quick("state={name: S}"), dataset, tmp_path)
    assert logged["source"] == "logged" and logged["log_loss"] is None
    assert logged["mean_neg_log_prob"] == pytest.approx(np.log(2))
    np.testing.assert_array_equal(np.load(logged["path"]), 0.5)

    cfg = quick("state={name: S}", "ope.behavior.source=model", "ope.behavior.model=logistic")
    model = prepare_behavior(cfg, dataset, tmp_path)
    assert model["source"] == "model" and model["model"] == "logistic" and model["path"] != logged["path"]
    assert model["folds"] == 5 and model["features"] == list(dataset.feature_names)  # all logged features
    assert 0 <= model["calibration_ece"] < 0.1
    assert model["log_loss"] == pytest.approx(np.log(2), abs=0.03)  # nothing to learn beyond a coin flip
    mu = np.load(model["path"])
    assert mu.shape == (dataset.n_transitions,) and np.all(np.abs(mu - 0.5) < 0.1)
    assert prepare_behavior(cfg, dataset, tmp_path) == model  # reused from disk by key
    import dataclasses

    unlogged = dataclasses.replace(dataset, schema=dataset.schema.model_copy(update={"propensity": None}))
    with pytest.raises(ConfigError, match="ope.behavior.source: 'logged', but the table has no propensity"):
        prepare_behavior(quick("state={name: S}", "ope.behavior.source=logged"), unlogged, tmp_path)
    auto = prepare_behavior(quick("state={name: S}", "ope.behavior.model=logistic"), unlogged, tmp_path)
    assert auto["source"] == "model"
