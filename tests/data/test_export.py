"""``rlformulate export ... --to parquet``: the logged table a study read, with its schema, read back identically."""

import json

import numpy as np
import pandas as pd
import pytest

from rlformulate.cli import main
from rlformulate.config.sections import DatasetConfig
from rlformulate.data.sources import open_dataset
from rlformulate.data.table import load_dataset
from rlformulate.studies import load_config
from tests.conftest import make_frame
from tests.own_logs import LABELS, sessions_frame, write_config


def _study_dir(tmp_path, frame):
    """A study directory as a run leaves it, for the two keys export reads: the config and the dataset it read."""
    cfg = load_config(write_config(tmp_path, frame))
    data = open_dataset(cfg.dataset, tmp_path / "sessions.csv")
    study = tmp_path / "outputs" / cfg.name
    study.mkdir(parents=True)
    (study / "result.json").write_text(json.dumps({"config": cfg.model_dump(mode="json", by_alias=True),
                                                   "dataset": data.summary()}))
    return study, data


def test_a_study_on_a_labelled_file_exports_its_table_and_reads_back_the_same(tmp_path, capsys):
    study, data = _study_dir(tmp_path, sessions_frame(n_sessions=3, n_steps=4))
    out = tmp_path / "export"
    assert main(["export", str(study), "--to", "parquet", "--output", str(out)]) == 0
    assert f"-> {out / 'dataset.parquet'}" in capsys.readouterr().out
    table, schema = pd.read_parquet(out / "dataset.parquet"), json.loads((out / "schema.json").read_text())
    assert schema["action_labels"] == LABELS and schema["action_size"] == 3
    assert table["automation"].tolist() == [LABELS[a] for a in data.frame["automation"]]  # the labels, as logged
    assert table["t"].tolist() == [0, 1, 2, 3] * 3 and "truncated" in table  # normalised as the study read it
    # dataset.source: file on the export, with no dataset.schema (schema.json beside it): the same table
    again = open_dataset(DatasetConfig(source="file", path=str(out / "dataset.parquet")), out / "dataset.parquet")
    pd.testing.assert_frame_equal(again.frame, data.frame)
    assert again.schema == data.schema and again.fingerprint == data.fingerprint


def test_a_stored_table_with_integer_actions_exports_as_it_is(tmp_path, schema):
    stored = tmp_path / "lunarlander-abc"
    stored.mkdir()
    make_frame().to_parquet(stored / "dataset.parquet", index=False)
    (stored / "schema.json").write_text(schema.model_dump_json())
    out = tmp_path / "export"
    assert main(["export", str(stored), "--to", "parquet", "--output", str(out)]) == 0
    original, exported = load_dataset(stored / "dataset.parquet"), load_dataset(out / "dataset.parquet")
    assert exported.fingerprint == original.fingerprint
    assert exported.frame["action"].dtype.kind == "i"


def test_a_target_that_is_not_a_study_or_a_dataset_is_rejected(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(tmp_path / "nowhere"), "--to", "parquet"]) == 2
    assert "nowhere: neither a study directory (with result.json) nor a dataset" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []  # no exports/ directory


def test_a_study_whose_file_changed_since_is_rejected(tmp_path, monkeypatch, capsys):
    study, _ = _study_dir(tmp_path, sessions_frame(n_sessions=3, n_steps=4))
    sessions_frame(n_sessions=3, n_steps=4, seed=1).to_csv(tmp_path / "sessions.csv", index=False)
    monkeypatch.chdir(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["export", str(study), "--to", "parquet"]) == 2
    assert "has changed since the study read it" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == before


@pytest.mark.parametrize("fmt", ["csv"])
def test_an_unknown_format_is_refused_by_the_parser(tmp_path, fmt):
    with pytest.raises(SystemExit) as exc:
        main(["export", str(tmp_path), "--to", fmt])
    assert exc.value.code == 2


def test_a_study_exports_to_minari_with_its_reward_and_reads_back(tmp_path, monkeypatch, capsys):
    from rlformulate.data.minari_source import read_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    study, data = _study_dir(tmp_path, sessions_frame(n_sessions=3, n_steps=4))
    assert main(["export", str(study), "--to", "minari", "--output", "test/my-study-v0"]) == 0
    assert "-> Minari dataset test/my-study-v0" in capsys.readouterr().out
    back, f = read_minari("test/my-study-v0").frame, data.frame
    np.testing.assert_array_equal(back[[f"obs_{i}" for i in range(5)]].to_numpy(),
                                  f[data.feature_names].to_numpy(dtype=np.float32).astype(np.float64))
    assert back["action"].tolist() == f["automation"].tolist()
    by_hand = f["task_error"] + f["idle_penalty"] + 0.5 * f["bonus"]  # the study's reward weights
    np.testing.assert_allclose(back["reward"].to_numpy(), by_hand.to_numpy(), rtol=0, atol=1e-12)
    assert back["terminal"].tolist() == f["done"].tolist() and back["truncated"].tolist() == f["truncated"].tolist()
    # the id is taken now: refused before anything is written
    assert main(["export", str(study), "--to", "minari", "--output", "test/my-study-v0"]) == 2
    assert "a local Minari dataset with this id exists already" in capsys.readouterr().err
