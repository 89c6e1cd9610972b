import numpy as np
import pytest

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import CandidateConfig
from rlformulate.formulation.spaces import (
    build_space,
    observe,
    offline_observations,
    projection_indices,
    union_space,
)

GROUPS = {"g1": ["a", "b"], "g2": ["c"]}
NOISE = {"name": "n0", "transform": "gaussian_noise", "params": {"std": 2.0}}


def space(name, features=(), groups=(), derived=()):
    cfg = CandidateConfig(name=name, features=list(features), groups=list(groups), derived=list(derived))
    return build_space(cfg, GROUPS, 0)


def test_unknown_feature_is_rejected_with_its_position():
    with pytest.raises(ConfigError, match=r"candidates\[0\].features\[1\].*'zz'"):
        space("S", ["a", "zz"])
    with pytest.raises(ConfigError, match=r"groups\[0\].*'physio'"):
        space("S", groups=["physio"])
    with pytest.raises(ConfigError, match="unknown transform 'nope'"):
        space("S", ["a"], derived=[{"name": "n", "transform": "nope"}])
    with pytest.raises(ConfigError, match="params.std"):
        space("S", ["a"], derived=[{"name": "n", "transform": "gaussian_noise", "params": {"std": -1}}])
    with pytest.raises(ConfigError, match="transform input 'q'"):
        space("S", ["a"], derived=[{"name": "n", "transform": "affine", "params": {"source": "q"}}])


def test_groups_and_union_order():
    s1 = space("S1", ["c", "a"])
    s2 = space("S2", groups=["g1"], derived=[NOISE])
    assert s1.columns == ["c", "a"]
    assert s2.columns == ["a", "b", "n0"]
    u = union_space([s1, s2], ["a", "b", "c"])
    assert u.columns == ["a", "b", "c", "n0"]
    assert projection_indices(s1, u).tolist() == [2, 0]
    assert projection_indices(s2, u).tolist() == [0, 1, 3]


def test_conflicting_derived_features_are_rejected():
    other = dict(NOISE, params={"std": 1.0})
    with pytest.raises(ConfigError, match="declared differently"):
        union_space([space("A", ["a"], derived=[NOISE]), space("B", ["a"], derived=[other])], ["a"])


def test_projection_of_union_equals_candidate_observations(dataset):
    s1 = space("S1", ["c", "a"], derived=[NOISE])
    s2 = space("S2", ["b"], derived=[NOISE])
    u = union_space([s1, s2], ["a", "b", "c"])
    union_obs = offline_observations(u, dataset.frame, seed=3)
    own = offline_observations(s1, dataset.frame, seed=3)
    np.testing.assert_array_equal(union_obs[:, projection_indices(s1, u)], own)
    # derived noise is a fixed function of (seed, name): reproducible, and new with a new seed
    np.testing.assert_array_equal(offline_observations(s1, dataset.frame, seed=3), own)
    assert not np.allclose(offline_observations(s1, dataset.frame, seed=4)[:, 2], own[:, 2])


def test_affine_and_online_noise():
    s = space("S", ["a"], derived=[{"name": "a2", "transform": "affine", "params": {"source": "a", "scale": 2, "shift": 1}}, NOISE])
    rng = np.random.default_rng(0)
    x = observe(s, {"a": np.array([0.0, 1.0, 2.0] * 1000)}, lambda d: rng)
    np.testing.assert_allclose(x[:3, 1], [1.0, 3.0, 5.0])
    assert abs(x[:, 2].std() - 2.0) < 0.1
