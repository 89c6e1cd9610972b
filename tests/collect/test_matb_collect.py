import numpy as np
import pandas as pd

from rlformulate.collect.matb import collect_matb
from rlformulate.config.collect import MATBCollectConfig
from rlformulate.data.table import load_dataset
from rlformulate.envs.matb import (
    ACTION_SIZE,
    FEATURE_GROUPS,
    REWARD_COMPONENTS,
    r3_weights,
    rule_based_action,
)

CFG = dict(participants=2, schedule=["UL", "OL"], block_s=60.0, epsilon=0.3)


def test_matb_dataset_is_a_valid_logged_table(tmp_path):
    path = collect_matb(MATBCollectConfig(**CFG), tmp_path / "ds", show_progress=False)
    ds = load_dataset(path)  # validates structure against schema.json
    f = ds.frame
    assert ds.n_episodes == 2 and ds.n_transitions == 2 * 24  # 2 x 60 s blocks / 5 s decisions
    assert set(ds.schema.features) == {"task", "physio", "wl"}
    assert ds.schema.features["wl"] == list(FEATURE_GROUPS["wl"])
    assert f.groupby("episode")["truncated"].sum().tolist() == [1, 1] and not f["terminal"].any()
    # the env reward is r3 = r1 + r2 over the logged components
    w = r3_weights(1.0, 1.0)
    total = sum(w[c] * f[f"r.{c}"] for c in REWARD_COMPONENTS)
    np.testing.assert_allclose(total, f["reward"], atol=1e-6)
    # propensities of an epsilon-greedy rule-based agent, recomputed from the logged observations
    feats = [c for cols in FEATURE_GROUPS.values() for c in cols]
    from rlformulate.envs.matb import FEATURES

    obs = f[list(FEATURES)].to_numpy(np.float64)
    greedy = np.array([rule_based_action(o) for o in obs])
    expect = np.where(f["action"] == greedy, 0.7 + 0.3 / ACTION_SIZE, 0.3 / ACTION_SIZE)
    np.testing.assert_allclose(f["behavior_prob"], expect, rtol=1e-6)
    assert set(feats) <= set(f.columns)


def test_same_config_same_data(tmp_path):
    a = pd.read_parquet(collect_matb(MATBCollectConfig(**CFG), tmp_path / "a", show_progress=False))
    b = pd.read_parquet(collect_matb(MATBCollectConfig(**CFG), tmp_path / "b", show_progress=False))
    pd.testing.assert_frame_equal(a, b)
