"""``dataset.source: minari``: a local Minari dataset (by id or by directory) read as the logged table."""

import json
import subprocess
import sys

import gymnasium as gym
import minari
import numpy as np
import pytest
import yaml
from minari.data_collector.episode_buffer import EpisodeBuffer

from rlformulate.config.sections import DatasetConfig
from rlformulate.data.sources import dataset_path, open_dataset
from tests.data.test_user_file_rejected import run_rejected
from tests.flows.test_own_logs_example import ROOT, TINY

LENGTHS, ENDS = (4, 5, 6, 7), ("terminal", "truncated", "neither", "terminal")


def _buffers(seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for i, (n, end) in enumerate(zip(LENGTHS, ENDS)):
        out.append(EpisodeBuffer(
            id=i, observations=rng.normal(size=(n + 1, 3)).astype(np.float32), actions=rng.integers(0, 3, n),
            rewards=rng.normal(size=n).tolist(), terminations=[False] * (n - 1) + [end == "terminal"],
            truncations=[False] * (n - 1) + [end == "truncated"]))
    return out


@pytest.fixture
def minari_root(tmp_path, monkeypatch):
    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    buffers = _buffers()
    minari.create_dataset_from_buffers("toy/demo-v0", buffers, action_space=gym.spaces.Discrete(3),
                                       observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
                                       algorithm_name="test")
    return root, buffers


def _open(path):
    cfg = DatasetConfig(source="minari", path=path)
    return open_dataset(cfg, dataset_path(cfg, ROOT))


def test_each_minari_step_is_one_row_with_its_observation_action_reward_and_end(minari_root):
    root, buffers = minari_root
    data = _open("toy/demo-v0")
    f, s = data.frame, data.schema
    assert s.features == {"obs": ["obs_0", "obs_1", "obs_2"]} and s.reward_components == ["reward"]
    assert s.action_size == 3 and data.n_episodes == 4 and data.n_transitions == sum(LENGTHS)
    for b, (_, rows) in zip(buffers, f.groupby("episode", sort=True)):
        n = len(b.actions)
        np.testing.assert_array_equal(rows[s.features["obs"]].to_numpy(), b.observations[:n].astype(np.float64))
        assert rows["action"].tolist() == list(b.actions) and rows["reward"].tolist() == pytest.approx(b.rewards)
        assert rows["step"].tolist() == list(range(n))
    last = f.groupby("episode").tail(1)
    assert last["terminal"].tolist() == [True, False, False, True]
    assert last["truncated"].tolist() == [False, True, True, False]  # ended with neither: cut, a timeout
    by_dir = _open(str(root / "toy/demo-v0"))
    assert by_dir.fingerprint == data.fingerprint


def _config(tmp_path, path, **dataset):
    cfg = {"name": "minari-study", "kind": "state_space", "seed": 0,
           "dataset": {"source": "minari", "path": path, **dataset},
           "candidates": [{"name": "S_orig", "groups": ["obs"]}, {"name": "S_less", "features": ["obs_0"]}],
           "ground_truth": {"enabled": False}}
    out = tmp_path / "study.yaml"
    out.write_text(yaml.safe_dump(cfg, sort_keys=False))
    return out


def test_an_unknown_id_and_a_schema_beside_it_are_rejected(minari_root, tmp_path, monkeypatch, capsys):
    err = run_rejected(tmp_path, monkeypatch, capsys, _config(tmp_path, "toy/nope-v0"))
    assert "dataset.path: 'toy/nope-v0' is neither a Minari dataset directory nor a local dataset id" in err
    assert "local ids: ['toy/demo-v0']" in err
    err = run_rejected(tmp_path, monkeypatch, capsys, _config(tmp_path, "toy/demo-v0", schema={
        "features": {"obs": ["obs_0"]}, "reward_components": ["reward"]}))
    assert "dataset.schema: a Minari dataset's columns are fixed" in err


def test_a_continuous_action_space_is_rejected(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    buffers = [EpisodeBuffer(id=b.id, observations=b.observations, actions=b.actions.reshape(-1, 1).astype(np.float32),
                             rewards=b.rewards, terminations=b.terminations, truncations=b.truncations)
               for b in _buffers()]
    minari.create_dataset_from_buffers("toy/box-v0", buffers, action_space=gym.spaces.Box(0, 3, (1,), np.float32),
                                       observation_space=gym.spaces.Box(-np.inf, np.inf, (3,), np.float32),
                                       algorithm_name="test")
    err = run_rejected(tmp_path, monkeypatch, capsys, _config(tmp_path, "toy/box-v0"))
    assert "toy/box-v0: action space Box(0.0, 3.0, (1,), float32); the studies need Discrete(n) actions" in err


@pytest.mark.slow
def test_a_state_space_study_runs_on_a_minari_dataset(minari_root, tmp_path, shared_api):
    out = tmp_path / "outputs"
    sets = [a for s in TINY for a in ("--set", s)]
    proc = subprocess.run([sys.executable, "-m", "rlformulate.cli", "run", str(_config(tmp_path, "toy/demo-v0")), *sets,
                           "--output-dir", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    result = json.loads((out / "minari-study/result.json").read_text())
    assert [c["status"] for c in result["candidates"]] == ["finished", "finished"]
    assert result["dataset"]["n_transitions"] == sum(LENGTHS) and result["dataset"]["n_episodes"] == 4
    assert result["dataset"]["path"] == "toy/demo-v0"
