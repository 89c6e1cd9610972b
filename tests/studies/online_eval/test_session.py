"""One participant session without Prefect: the agents' view of the simulator, RLFT's fine-tuning, determinism."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from rlformulate import load_config
from rlformulate.collect.matb import collect_matb
from rlformulate.config.collect import MATBCollectConfig
from rlformulate.config.sections import CandidateConfig, CQLConfig, DatasetConfig
from rlformulate.data.sources import open_dataset
from rlformulate.envs.matb import FEATURES
from rlformulate.envs.matb.metrics import METRICS
from rlformulate.formulation.rewards import build_reward
from rlformulate.formulation.spaces import build_space, offline_observations
from rlformulate.policies.trained import train_cql_policy
from rlformulate.studies.online_eval import plan_sessions, run_session
from rlformulate.studies.online_eval.evaluate import FinetunedAgent, PolicyAgent

QUICK = Path(__file__).resolve().parents[3] / "configs/matb/online_eval.quick.yaml"
COLLECT = {"env": "rlformulate/MATB-v0", "participants": 2, "block_s": 10.0}


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """As a study's task runs (runtime.torch_threads: 1): no oversubscribed cores."""
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """(config, dataset, policy handle dict, work dir): a tiny CQL policy on task + wl features."""
    work = tmp_path_factory.mktemp("session")
    cfg = load_config(QUICK, ["participants.n=2", "session.block_s=10", "agents.rl=study:x/y",
                              "agents.finetune.n_steps=40", "agents.finetune.n_steps_per_epoch=20"])
    dataset = open_dataset(DatasetConfig(source="matb", collect=COLLECT),
                           collect_matb(MATBCollectConfig(**COLLECT), work / "data", show_progress=False))
    cand = CandidateConfig(name="S_task+wl", groups=["task", "wl"])
    space = build_space(cand, dataset.schema.features, 0)
    handle = train_cql_policy("tiny", dataset, space, cand, build_reward(cfg.reward, dataset.schema.reward_components),
                              CQLConfig(n_steps=60, n_steps_per_epoch=60, hidden_units=[16, 16], batch_size=16),
                              1.0, 0.99, 0, work, "tiny")
    return cfg, dataset, handle, work


def test_the_policy_sees_its_features_of_the_observation_as_the_study_saw_them_in_the_table(setup):
    cfg, dataset, handle, _ = setup
    agent = PolicyAgent(handle, cfg.seed)
    assert agent.space.columns == list(handle.features)
    rows = dataset.frame.iloc[[3, 17]]
    logged = offline_observations(agent.space, rows, cfg.seed)  # what the state-space study trained on
    online = np.vstack([agent.features_of(r[list(FEATURES)].to_numpy(np.float32)) for _, r in rows.iterrows()])
    np.testing.assert_array_equal(online, logged)
    assert agent.act(rows.iloc[0][list(FEATURES)].to_numpy(np.float32)) == int(agent.algo.predict(logged[:1])[0])


def test_rlft_fine_tunes_on_the_logged_data_plus_every_decision_of_the_session(setup):
    cfg, dataset, handle, _ = setup
    reward = build_reward(cfg.reward, dataset.schema.reward_components)
    agent = FinetunedAgent(handle, cfg.seed, dataset, reward, cfg.agents.finetune, [0, 1])
    frame = dataset.frame
    obs = [frame.iloc[i][list(FEATURES)].to_numpy(np.float32) for i in range(4)]
    comps = {c: 1.0 for c in dataset.schema.reward_components}
    for a, b in zip(obs[:-1], obs[1:]):
        agent.record(a, 2, comps, b)
    x = agent.features_of(obs[0])
    before = agent.algo.predict_value(x, np.array([2]))
    done = agent.after_block(0)
    assert done["session_transitions"] == 3
    # d3rlpy drops the last step of each timed-out episode: the logged episodes' last steps, not the session's
    assert done["transitions"] == len(frame) - dataset.n_episodes + 3
    assert np.isfinite(done["loss"])
    assert agent.algo.predict_value(x, np.array([2])) != pytest.approx(before)  # the weights moved
    assert agent.session_arrays()[2][:3].tolist() == pytest.approx([reward.of_components(comps)] * 3)


def test_the_same_seed_gives_the_same_table_and_another_scenario_another(setup):
    cfg, dataset, handle, work = setup
    sessions = plan_sessions(cfg)
    assert sorted(s.agent for s in sessions) == ["RB", "RB", "RL", "RLFT"]
    policy = handle.to_dict()

    def table(c, out, agents=("RB", "RL", "RLFT")):
        return pd.DataFrame([r for s in plan_sessions(c) if s.agent in agents
                             for r in run_session(c, s, dataset, policy, out)["rows"]])

    first = table(cfg, work / "a")
    assert len(first) == 4 * 4 * len(METRICS)
    assert set(first["agent"]) == {"RB", "RL", "RLFT"} and set(first["condition"]) == {"UL", "NL", "OL", "overall"}
    pd.testing.assert_frame_equal(table(cfg, work / "b"), first)
    rb = first[first["agent"] == "RB"].reset_index(drop=True)
    other = table(cfg.model_copy(update={"seed": 1}), work / "c", agents=("RB",))  # other scenarios
    assert not other["value"].fillna(-1).equals(rb["value"].fillna(-1))
