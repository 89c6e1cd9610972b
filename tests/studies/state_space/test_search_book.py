"""The search's bookkeeping in Optuna (no training): rung decisions by the pruner's rule, the budget, resuming."""

import numpy as np
import pytest

from rlformulate import load_config
from rlformulate.config.load import ConfigError
from rlformulate.studies.state_space.rungs import fqe_steps_at, rung_steps
from rlformulate.studies.state_space.search import SearchBook
from tests.flows.tiny import QUICK, TINY

NAMES = [f"c{i}" for i in range(9)]
SCORES = {n: float(s) for n, s in zip(NAMES, [3.0, 8.0, 1.0, 6.0, 0.0, 7.0, 2.0, 5.0, 4.0])}


def config(*extra):
    cands = "[" + ", ".join(f"{{name: {n}, features: [x, y]}}" for n in NAMES) + "]"
    return load_config(QUICK, TINY + [f"candidates={cands}", "search.strategy=successive_halving", "search.min_steps=100",
                                      "search.max_steps=900", "train.n_steps=900", *extra])


def record(name, rung, score, steps):
    return {"rung": rung, "steps": steps[rung], "score": score, "policy_dir": f"/ckpt/{name}/{rung}",
            "cql_steps": steps[rung] - (steps[rung - 1] if rung else 0), "fqe_steps": 100, "mlflow_run_id": None}


def asha(order, scores, rf):
    """Asynchronous successive halving, written out: promoted if among the top max(1, i // rf) of the first i."""
    seen, promoted = [], set()
    for name in order:
        seen.append(scores[name])
        if scores[name] >= sorted(seen, reverse=True)[max(1, len(seen) // rf) - 1]:
            promoted.add(name)
    return promoted


def test_rungs_and_fqe_steps_of_a_config():
    cfg = config()
    assert rung_steps(cfg) == [100, 300, 900]
    assert [fqe_steps_at(cfg, k) for k in range(3)] == [100, 100, 200]  # 200 * 100/900 -> 1 epoch at least; full last
    assert rung_steps(config("search.max_steps=500")) == [100, 300, 500]  # the last rung capped at max_steps
    assert rung_steps(config("search.min_steps=null")) == [100, 300, 900]  # default: max / rf^2


@pytest.mark.parametrize("setting, message", [
    ("search.min_steps=150", "search.min_steps: 150 is not a multiple of train.n_steps_per_epoch (100)"),
    ("search.max_steps=950", "search.max_steps: 950 is not a multiple of train.n_steps_per_epoch"),
    ("search.min_steps=1000", "search.min_steps: 1000 is more than search.max_steps (900"),
    ("search.reduction_factor=1", "search.reduction_factor"),
    ("search.strategy=grid", "search.strategy"),
])
def test_bad_search_settings_name_the_field(setting, message):
    with pytest.raises(ConfigError, match=message.replace("(", r"\(").replace(")", r"\)")):
        config(setting)


def test_the_pruner_keeps_the_top_share_in_the_seeded_order_and_the_budget_adds_up(tmp_path):
    cfg = config()
    keys = {n: "k" + n for n in NAMES}
    book = SearchBook(cfg, tmp_path, keys)
    steps = book.steps
    assert book.alive(0) == NAMES and {t.params["candidate"] for t in book.study.trials} == set(NAMES)
    for n in NAMES:
        book.record(n, record(n, 0, SCORES[n], steps))
    decisions = book.decide(0)
    order = [NAMES[i] for i in np.random.default_rng([cfg.seed, 0]).permutation(len(NAMES))]
    promoted = asha(order, SCORES, 3)
    assert {n for n, d in decisions.items() if d == "promoted"} == promoted
    assert {n for n, d in decisions.items() if d == "pruned"} == set(NAMES) - promoted
    assert "c1" in promoted and len(promoted) >= 9 // 3  # the best always goes on; asynchronous halving keeps at
    # least the top third (more when an early decider was the best so far: here c4, first in the order, goes on)
    assert book.alive(1) == [n for n in NAMES if n in promoted]
    assert {n: book.state(n) for n in NAMES} == {n: "RUNNING" if n in promoted else "PRUNED" for n in NAMES}

    # a second book on the same storage (a rerun): the decisions stand, nothing is decided twice
    again = SearchBook(cfg, tmp_path, keys)
    assert again.alive(1) == book.alive(1) and again.decide(0) == {}
    assert again.last_checkpoint("c1", 1) == "/ckpt/c1/0" and again.reported("c1", 0) and not again.reported("c1", 1)

    for n in again.alive(1):
        again.record(n, record(n, 1, SCORES[n], steps))
    again.decide(1)
    for n in again.alive(2):
        again.record(n, {**record(n, 2, SCORES[n], steps), "entry": {"name": n, "status": "finished"}})
    final = again.decide(2)
    assert set(final.values()) == {"complete"} and "c1" in final
    assert again.entry("c1")["status"] == "finished" and again.entry("c4") is None
    through = [n for n in NAMES if again.state(n) == "COMPLETE"]
    reached = {n: len(again.rungs_of(n)) for n in NAMES}
    budget = again.budget()
    assert budget["cql_steps"] == sum(steps[reached[n] - 1] for n in NAMES)  # each rung trains on from the last
    assert budget["fqe_steps"] == 100 * sum(reached.values())
    assert budget["exhaustive_steps"] == 9 * 900 + 9 * 200
    assert budget["fraction"] == round(budget["steps"] / 9900, 4) and budget["fraction"] < 0.5
    assert again.study.best_trial.params["candidate"] == "c1" and "c1" in through


def test_hyperband_decides_with_its_own_pruner(tmp_path):
    import optuna

    book = SearchBook(config("search.strategy=hyperband"), tmp_path, {n: n for n in NAMES})
    assert isinstance(book.study.pruner, optuna.pruners.HyperbandPruner)
    for n in NAMES:
        book.record(n, record(n, 0, SCORES[n], book.steps))
    decisions = book.decide(0)
    assert len(decisions) == 9 and decisions["c1"] == "promoted"


def test_the_search_configs_have_31_and_63_candidates():
    root = QUICK.parents[2]
    lunar = load_config(root / "configs/lunarlander/state_space.search.yaml")
    assert len(lunar.candidates) == 31 and lunar.search.strategy == "successive_halving"
    full = next(c for c in lunar.candidates if c.name == "position+velocity+angle+legs+noise")
    assert full.features == ["x", "y", "vx", "vy", "angle", "angular_velocity", "left_leg", "right_leg"]
    assert [d.name for d in full.derived] == ["noise_0", "noise_1"]
    assert next(c for c in lunar.candidates if c.name == "noise").features == []
    assert rung_steps(lunar) == [2000, 6000, 18000]
    matb = load_config(root / "configs/matb/state_space.search.yaml")
    assert len(matb.candidates) == 63
    every = next(c for c in matb.candidates if c.name == "sysmon+tracking+resman+comm+physio+wl")
    assert len(every.features) == len(set(every.features)) == 33 + 21 + 6  # every MATB feature once
