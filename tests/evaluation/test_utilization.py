import numpy as np
import pytest

from rlformulate.evaluation.utilization import state_utilization


class LinearQ:
    """Q(s, a) = s @ W[:, a]: utilization is known in closed form."""

    def __init__(self, W):
        self.W = np.asarray(W, dtype=np.float64)
        self.action_size = self.W.shape[1]

    def predict_value(self, obs, actions):
        return (obs @ self.W)[np.arange(len(obs)), actions]


def test_feature_the_q_function_ignores_has_zero_utilization():
    obs = np.random.default_rng(0).normal(size=(4000, 3)).astype(np.float32)
    su = state_utilization(LinearQ([[1.0, 2.0], [0.0, 0.0], [0.0, 0.0]]), obs, ["a", "b", "c"],
                           {"g1": ["a"], "g2": ["b"]})
    assert su["features"] == pytest.approx({"a": 1.0, "b": 0.0, "c": 0.0})
    assert su["groups"] == pytest.approx({"g1": 1.0, "g2": 0.0, "other": 0.0})


def test_utilization_is_proportional_to_the_weight_norm_for_iid_features():
    # shuffling feature i moves Q by (x_i - x_i') * W[i]; for iid features E|x_i - x_i'| is the same,
    # so D_i is proportional to ||W[i]|| and SU = ||W[i]|| / sum_j ||W[j]||
    W = np.array([[3.0, 4.0], [1.0, 0.0], [0.0, 2.0]])
    obs = np.random.default_rng(1).normal(size=(20000, 3)).astype(np.float32)
    su = state_utilization(LinearQ(W), obs, ["a", "b", "c"], {"m": ["a", "b"]}, repeats=2)
    norms = np.linalg.norm(W, axis=1)
    np.testing.assert_allclose(list(su["features"].values()), norms / norms.sum(), atol=0.01)
    assert su["groups"]["m"] == pytest.approx((norms[0] + norms[1]) / norms.sum(), abs=0.01)
    assert sum(su["features"].values()) == pytest.approx(1.0)


def test_an_agent_that_uses_no_feature_has_undefined_utilization(tmp_path):
    import json
    import math

    import numpy as np
    from rich.console import Console

    from rlformulate.evaluation.utilization import state_utilization
    from rlformulate.files import write_json_atomic
    from rlformulate.studies.state_space.report import _render_utilization

    class ConstantQ:
        action_size = 2

        def predict_value(self, obs, actions):
            return np.ones(len(obs))

    obs = np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)
    su = state_utilization(ConstantQ(), obs, ["a", "b", "c"], {"g1": ["a"], "g2": ["b", "c"]})
    assert all(math.isnan(v) for v in su["features"].values())  # was 1/3 each
    assert set(su["groups"]) == {"g1", "g2"} and all(math.isnan(v) for v in su["groups"].values())
    back = json.loads(write_json_atomic({"state_utilization": su}, tmp_path / "r.json").read_text())
    assert back["state_utilization"] == {"features": {"a": None, "b": None, "c": None},
                                         "groups": {"g1": None, "g2": None}}
    for groups in (su["groups"], back["state_utilization"]["groups"]):  # in memory (NaN) and read back (null)
        console = Console(record=True, width=120)
        _render_utilization([{"name": "flat", "state_utilization": {"groups": groups}},
                             {"name": "ok", "state_utilization": {"groups": {"g1": 0.25, "g2": 0.75}}}], console)
        text = console.export_text()
        assert "undefined" in text and "25.0%" in text and "nan" not in text
