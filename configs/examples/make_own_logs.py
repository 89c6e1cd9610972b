"""Regenerate ``configs/examples/own_logs.csv``: a log as a user's own system would write it.

The sessions come from the MATB-II simulator (the paper's rule-based automation agent with
epsilon-random exploration), then are written the way an HRI study's logger might: a session id,
the time in seconds, the automation decision as a text label, reward components named as they
are (no ``r.`` prefix), the behaviour policy's probability of the logged decision, and no
terminal or truncated column (each session simply ends). Run from the repository root:

    .venv/bin/python configs/examples/make_own_logs.py
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import pandas as pd

from rlformulate.collect.matb import COMPONENT_PREFIX, collect_matb
from rlformulate.config.collect import MATBCollectConfig
from rlformulate.envs.matb import ACTION_MEANINGS, DECISION_S, REWARD_COMPONENTS

OUT = Path(__file__).with_name("own_logs.csv")
COLLECT = MATBCollectConfig(seed=0, participants=6, sessions_per_participant=1, block_s=60.0, epsilon=0.2)
FEATURES = {  # a few columns of each of the simulator's groups
    "task": ["sysmon_oldest_failure_s", "track_error_px", "resman_tanks_out", "comm_prompt_pending", "engaged_tracking"],
    "physio": ["hr_mean", "hrv_mean", "resp_mean", "posture_mean"],
    "wl": ["wl_overall"],
}


def own_logs() -> pd.DataFrame:
    assert not {c for cols in FEATURES.values() for c in cols} & set(REWARD_COMPONENTS), "a feature named as a component"
    with tempfile.TemporaryDirectory() as tmp:
        frame = pd.read_parquet(collect_matb(COLLECT, Path(tmp) / "matb", show_progress=False))
    out = pd.DataFrame({
        "session_id": [f"P{e:02d}" for e in frame["episode"]],
        "time_s": frame["step"] * DECISION_S,
        "automation": [ACTION_MEANINGS[a] for a in frame["action"]],
    })
    for cols in FEATURES.values():
        for c in cols:
            out[c] = frame[c].round(4)
    for c in REWARD_COMPONENTS:
        out[c] = frame[COMPONENT_PREFIX + c].round(4)
    out["p_action"] = frame["behavior_prob"].round(6)
    return out


if __name__ == "__main__":
    logs = own_logs()
    logs.to_csv(OUT, index=False)
    print(f"{OUT}: {len(logs)} rows, {logs['session_id'].nunique()} sessions, actions {sorted(logs['automation'].unique())}")
