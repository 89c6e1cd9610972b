"""A user's own log, as the issue's config describes it: sessions with labelled actions and components named as they are."""

from pathlib import Path

import numpy as np
import pandas as pd
import yaml

FEATURES = {"task": ["tracking_err", "gauges_out", "tank_a"], "physio": ["hr", "hrv"]}
SCHEMA = {
    "episode": "session_id", "step": "t", "action": "automation", "terminal": "done", "propensity": "p_action",
    "component_prefix": "", "reward_components": ["task_error", "idle_penalty", "bonus"], "features": FEATURES,
}
LABELS = ["auto", "manual", "off"]


def sessions_frame(n_sessions: int = 6, n_steps: int = 8, seed: int = 0) -> pd.DataFrame:
    """Sessions ``s0``, ``s1``, ... of ``n_steps`` steps (1-based ``t``); even sessions end ``done``."""
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n_sessions):
        for t in range(1, n_steps + 1):
            rows.append({
                "session_id": f"s{s}", "t": t, "automation": LABELS[int(rng.integers(3))],
                "done": t == n_steps and s % 2 == 0, "note": "ok",
                **{c: float(rng.normal()) for cols in FEATURES.values() for c in cols},
                "task_error": -abs(float(rng.normal())), "idle_penalty": -0.1, "bonus": float(t == n_steps),
                "p_action": 1 / 3,
            })
    return pd.DataFrame(rows)


def study_config(path: Path, **dataset) -> dict:
    """The issue's config, verbatim but for the path (and any extra dataset keys)."""
    return {
        "name": "my-study", "kind": "state_space",
        "dataset": {"source": "file", "path": str(path), "schema": dict(SCHEMA), **dataset},
        "reward": {"weights": {"task_error": 1.0, "idle_penalty": 1.0, "bonus": 0.5}},
        "candidates": {"from_groups": "all_combinations"},
        "ground_truth": {"enabled": False},
    }


def write_config(tmp: Path, frame: pd.DataFrame | None, name: str = "sessions.csv", **dataset) -> Path:
    """Write ``frame`` (unless None) as ``tmp/name`` and the study config as ``tmp/study.yaml``; returns the config."""
    data = tmp / name
    if frame is not None:
        frame.to_parquet(data) if name.endswith(".parquet") else frame.to_csv(data, index=False)
    cfg = tmp / "study.yaml"
    cfg.write_text(yaml.safe_dump(study_config(data, **dataset), sort_keys=False))
    return cfg


REWARDS = [{"name": "r1", "weights": {"task_error": 1.0, "idle_penalty": 1.0}}, {"name": "r2", "weights": {"bonus": 1.0}},
           {"name": "r3", "weights": {"task_error": 1.0, "idle_penalty": 1.0, "bonus": 0.5}}]


def write_kind_config(tmp: Path, frame: pd.DataFrame, kind: str, **keys) -> Path:
    """The issue's dataset spec (``write_config``) under another study kind: ``keys`` replace its candidates."""
    cfg = write_config(tmp, frame)
    study = yaml.safe_load(cfg.read_text())
    del study["candidates"]
    if kind == "reward":
        del study["reward"]
    study.update(name=f"my-{kind.replace('_', '-')}", kind=kind, **keys)
    cfg.write_text(yaml.safe_dump(study, sort_keys=False))
    return cfg
