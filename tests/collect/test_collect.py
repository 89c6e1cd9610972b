"""Tiny end-to-end Lunar Lander collection: files, columns, episode structure, propensities."""

import json

import d3rlpy
import numpy as np
import pandas as pd
import pytest
from pydantic import ValidationError

import rlformulate.collect.logger as collect_logger
from rlformulate.collect import (
    BehaviorSpec,
    CollectConfig,
    DDQNConfig,
    collect_lunarlander,
)
from rlformulate.collect.rollout import env_reset_seed, episode_seeds
from rlformulate.envs.lunarlander import (
    FEATURES,
    REWARD_COMPONENTS,
    heuristic_action,
    make_env,
)

BEHAVIORS = [
    {"policy": "ddqn_best", "epsilon": 0.3, "episodes": 3},
    {"policy": "ddqn_avg", "episodes": 2},
    {"policy": "random", "episodes": 3},
    {"policy": "heuristic", "epsilon": 0.2, "episodes": 3},
]


def tiny_config(**overrides) -> CollectConfig:
    ddqn = DDQNConfig(
        n_steps=600, n_steps_per_epoch=200, eval_interval_steps=200, eval_episodes=2,
        avg_checkpoint_step=400, update_start_step=100, explore_decay_steps=500,
        batch_size=32, hidden_units=[64, 64],
    )
    return CollectConfig(seed=7, ddqn=ddqn, behavior=BEHAVIORS, **overrides)


@pytest.fixture(scope="module")
def collected(tmp_path_factory):
    out = collect_lunarlander(tiny_config(), tmp_path_factory.mktemp("c") / "run", show_progress=False)
    return out, pd.read_parquet(out / "dataset.parquet")


def test_files_and_schema(collected):
    out, _ = collected
    assert sorted(p.name for p in out.iterdir()) == ["collect.json", "dataset.parquet", "policies", "schema.json"]
    assert sorted(p.name for p in (out / "policies").iterdir()) == ["ddqn_avg.d3", "ddqn_best.d3"]
    assert not [p for p in out.parent.iterdir() if p.name != out.name]  # no temp dir left
    schema = json.loads((out / "schema.json").read_text())
    assert schema == {
        "features": {"state": list(FEATURES)}, "reward_components": list(REWARD_COMPONENTS),
        "component_prefix": "r.", "episode": "episode", "step": "step", "action": "action",
        "terminal": "terminal", "truncated": "truncated", "propensity": "behavior_prob",
        "behavior_policy": "behavior_policy", "action_size": 4,
    }


def test_collect_record(collected):
    out, df = collected
    rec = json.loads((out / "collect.json").read_text())
    assert CollectConfig.model_validate(rec["config"]) == tiny_config()
    assert [p["step"] for p in rec["ddqn"]["eval_curve"]] == [200, 400, 600]
    best = max(p["return_mean"] for p in rec["ddqn"]["eval_curve"])
    assert rec["ddqn"]["checkpoints"]["ddqn_best"]["return_mean"] == best
    assert rec["ddqn"]["checkpoints"]["ddqn_avg"]["step"] == 400
    for summary, spec in zip(rec["behaviors"], BEHAVIORS):
        assert summary["policy"] == spec["policy"] and summary["episodes"] == spec["episodes"]
        rows = df[df.behavior_policy == spec["policy"]]
        assert summary["return_mean"] == pytest.approx(rows.groupby("episode").reward.sum().mean())
    assert rec["n_steps"] == len(df)


def test_column_dtypes(collected):
    _, df = collected
    expected = {"episode": "int64", "step": "int64", "action": "int64", "reward": "float64",
                "terminal": "bool", "truncated": "bool", "behavior_epsilon": "float64", "behavior_prob": "float64",
                **{f: "float32" for f in FEATURES}, **{"r." + c: "float64" for c in REWARD_COMPONENTS}}
    assert {c: str(df[c].dtype) for c in expected} == expected
    assert pd.api.types.is_string_dtype(df.behavior_policy)
    assert len(df.columns) == len(expected) + 1


def test_episode_structure(collected):
    _, df = collected
    n_episodes = sum(b["episodes"] for b in BEHAVIORS)
    assert df.episode.unique().tolist() == list(range(n_episodes))
    assert df.groupby("episode").behavior_policy.first().tolist() == [
        b["policy"] for b in BEHAVIORS for _ in range(b["episodes"])
    ]
    for _, ep in df.groupby("episode"):
        assert ep.step.tolist() == list(range(len(ep)))
        ends = (ep.terminal | ep.truncated).to_numpy()
        assert ends[-1] and not ends[:-1].any()
    assert not (df.terminal & df.truncated).any()
    assert df.action.between(0, 3).all()


def test_rewards_decompose(collected):
    _, df = collected
    comps = df[["r." + c for c in REWARD_COMPONENTS]].sum(axis=1)
    assert np.abs(comps - df.reward).max() <= 1e-5
    ends = df[df.terminal]
    assert set(ends.reward) <= {-100.0, 100.0}
    assert (ends["r.terminal"] == ends.reward).all() and (ends["r.fuel"] == 0).all()
    assert (df.loc[~df.terminal, "r.terminal"] == 0).all()


@pytest.mark.parametrize("behavior_index, policy", [(2, "random"), (3, "heuristic")])
def test_logged_episode_replays_in_env(collected, behavior_index, policy):
    """Replaying the logged actions from the episode's seed reproduces obs (before each action) and rewards."""
    _, df = collected
    first = sum(b["episodes"] for b in BEHAVIORS[:behavior_index])
    ep = df[df.episode == first + 1]
    assert (ep.behavior_policy == policy).all()
    seq = episode_seeds(7, 0, behavior_index, n=2)[1]
    env = make_env()
    obs, _ = env.reset(seed=env_reset_seed(seq))
    for row in ep.itertuples(index=False):
        np.testing.assert_array_equal(obs, np.array([getattr(row, f) for f in FEATURES], dtype=np.float32))
        obs, reward, terminated, truncated, _ = env.step(row.action)
        assert (reward, terminated, truncated) == (row.reward, row.terminal, row.truncated)
    env.close()


def _greedy(df_rows: pd.DataFrame, policy: str, out) -> np.ndarray:
    obs = df_rows[list(FEATURES)].to_numpy()
    if policy == "heuristic":
        env = make_env()
        return np.array([heuristic_action(env, o) for o in obs])
    algo = d3rlpy.load_learnable(str(out / "policies" / f"{policy}.d3"), device=False)
    return algo.predict(obs)


@pytest.mark.parametrize("policy", ["ddqn_best", "ddqn_avg", "heuristic", "random"])
def test_behavior_prob_is_epsilon_greedy(collected, policy):
    out, df = collected
    rows = df[df.behavior_policy == policy]
    eps = {b["policy"]: b.get("epsilon", 1.0 if b["policy"] == "random" else 0.0) for b in BEHAVIORS}[policy]
    assert (rows.behavior_epsilon == eps).all()
    if policy == "random":
        assert (rows.behavior_prob == 0.25).all()
        return
    is_greedy = rows.action.to_numpy() == _greedy(rows, policy, out)
    expected = np.where(is_greedy, (1 - eps) + eps / 4, eps / 4)
    np.testing.assert_array_equal(rows.behavior_prob.to_numpy(), expected)
    if eps > 0:  # some exploratory non-greedy actions were logged
        assert (~is_greedy).any()


def test_same_config_same_data(collected, tmp_path):
    _, df = collected
    again = pd.read_parquet(collect_lunarlander(tiny_config(), tmp_path / "again", show_progress=False) / "dataset.parquet")
    pd.testing.assert_frame_equal(df, again)


def test_other_seed_other_data(tmp_path):
    cfg = CollectConfig(seed=1, behavior=[{"policy": "random", "episodes": 2}])
    cfg2 = cfg.model_copy(update={"seed": 2})
    a = pd.read_parquet(collect_lunarlander(cfg, tmp_path / "a", show_progress=False) / "dataset.parquet")
    b = pd.read_parquet(collect_lunarlander(cfg2, tmp_path / "b", show_progress=False) / "dataset.parquet")
    assert not a[list(FEATURES)].head(1).equals(b[list(FEATURES)].head(1))
    assert not (tmp_path / "a" / "policies").exists()


def test_failure_leaves_nothing(tmp_path, monkeypatch):
    def boom(*args, **kwargs):
        raise RuntimeError("training failed")

    monkeypatch.setattr(collect_logger, "train_ddqn", boom)
    with pytest.raises(RuntimeError, match="training failed"):
        collect_lunarlander(tiny_config(), tmp_path / "out", show_progress=False)
    assert list(tmp_path.iterdir()) == []


def test_refuses_non_empty_out_dir(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "keep.txt").write_text("x")
    cfg = CollectConfig(behavior=[{"policy": "random", "episodes": 1}])
    with pytest.raises(FileExistsError, match="overwrite"):
        collect_lunarlander(cfg, tmp_path / "out", show_progress=False)
    collect_lunarlander(cfg, tmp_path / "out", show_progress=False, overwrite=True)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["collect.json", "dataset.parquet", "schema.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_config_errors_name_the_field():
    with pytest.raises(ValidationError, match="ddqn"):
        CollectConfig(behavior=[{"policy": "ddqn_best", "episodes": 1}])
    with pytest.raises(ValidationError, match="n_steps_per_epoch"):
        DDQNConfig(n_steps=100, n_steps_per_epoch=200, eval_interval_steps=50, avg_checkpoint_step=50)
    with pytest.raises(ValidationError, match="avg_checkpoint_step"):
        DDQNConfig(n_steps=1000, n_steps_per_epoch=100, eval_interval_steps=100, avg_checkpoint_step=2000)
    with pytest.raises(ValidationError, match="extra"):
        BehaviorSpec(policy="heuristic", episodes=1, eps=0.1)
    with pytest.raises(ValidationError, match="epsilon"):
        BehaviorSpec(policy="random", epsilon=0.5, episodes=1)
    with pytest.raises(ValidationError):
        BehaviorSpec(policy="heuristic", epsilon=1.5, episodes=1)
    with pytest.raises(ValidationError):
        CollectConfig(behavior=[])
    assert BehaviorSpec(policy="random", episodes=1).epsilon == 1.0


@pytest.mark.parametrize("trainer", ["d3rlpy", "fast"])
def test_both_trainers_save_the_checkpoints(tmp_path, trainer):
    """Stock fit_online and the fast path keep the same checkpoints: best of the eval curve, avg at its step."""
    from rlformulate.collect.ddqn import train_ddqn

    cfg = tiny_config()
    cfg.ddqn.trainer = trainer
    rec = train_ddqn(cfg, tmp_path, show_progress=False)
    assert rec["trainer"] == trainer
    assert sorted(p.name for p in (tmp_path / "policies").iterdir()) == ["ddqn_avg.d3", "ddqn_best.d3"]
    curve = rec["eval_curve"]
    assert [p["step"] for p in curve] == [200, 400, 600]
    best = rec["checkpoints"]["ddqn_best"]
    first_best = next(p for p in curve if p["return_mean"] == max(q["return_mean"] for q in curve))
    assert (best["step"], best["return_mean"]) == (first_best["step"], first_best["return_mean"])
    assert rec["checkpoints"]["ddqn_avg"]["step"] == 400
    assert rec["checkpoints"]["ddqn_avg"]["return_mean"] == next(p["return_mean"] for p in curve if p["step"] == 400)
    assert best["holdout_episodes"] == 2 and np.isfinite(best["holdout_return_mean"])
    # the saved best model is the one that was evaluated: re-evaluating it gives its eval return
    from rlformulate.collect.ddqn import evaluate_greedy, load_policy

    again, _ = evaluate_greedy(load_policy(tmp_path / best["path"]), cfg, 2)
    assert again == pytest.approx(best["return_mean"])
    if trainer == "fast":
        assert sum(p["episodes"] for p in rec["train_return_curve"]) == rec["train_episodes"] > 0


def test_ddqn_options_that_need_the_fast_trainer():
    base = dict(n_steps=1000, n_steps_per_epoch=100, eval_interval_steps=100, avg_checkpoint_step=100)
    with pytest.raises(ValidationError, match="target_tau"):
        DDQNConfig(**base, trainer="d3rlpy", target_tau=0.01)
    with pytest.raises(ValidationError, match="compile"):
        DDQNConfig(**base, trainer="d3rlpy", compile=True)
    assert DDQNConfig(**base).trainer == "fast"
    assert not DDQNConfig(**base).compiled and DDQNConfig(**{**base, "n_steps": 30_000}).compiled


def test_checkpoints_are_hashed_when_saved_and_a_changed_one_is_not_unpickled(collected, tmp_path):
    from rlformulate.collect.ddqn import load_policy
    from rlformulate.files import file_sha256

    out, _ = collected
    saved = json.loads((out / "collect.json").read_text())["ddqn"]["checkpoints"]
    for name, record in saved.items():
        assert record["sha256"] == file_sha256(out / "policies" / f"{name}.d3")
    changed = tmp_path / "ddqn_best.d3"
    changed.write_bytes((out / "policies/ddqn_best.d3").read_bytes() + b"\0")  # any other bytes
    with pytest.raises(ValueError, match="was recorded when it was saved"):
        load_policy(changed, saved["ddqn_best"]["sha256"])
    assert load_policy(out / "policies/ddqn_best.d3", saved["ddqn_best"]["sha256"]) is not None


# The episodes of the lockstep loop before issue 31's item 5 moved it (per episode: length, return, sum of
# actions, of behaviour probabilities, of reward components and of observations, terminated, truncated; and
# the lengths in the order the episodes ended): the same seeds must give the same data, whatever loop plays them.
RUN_EPISODES_PINS = [
    ("heuristic", 0.3, 2, 300, [
        (96, -39.65404458461798, 128, 57.6, -39.65404458461797, 53.88725932710804, True, False),
        (77, 27.5716373834058, 116, 51.275, 27.571637383405793, -21.24990445812, True, False),
        (87, -33.52107627279379, 118, 52.02499999999999, -33.52107627279379, -42.20875383145176, True, False),
        (300, 217.72680774448108, 292, 184.89999999999998, 217.7268077444811, 216.8614805961327, False, True),
        (300, 154.53028309226727, 300, 186.29999999999998, 154.5302830922673, 352.5735743034704, False, True),
    ], [77, 96, 87, 300, 300]),
    ("heuristic", 0.05, 3, 1000, [
        (206, 245.2812516283427, 199, 190.67500000000007, 245.28125162834266, 120.78006235696846, True, False),
        (199, 277.8812705215497, 192, 186.78750000000008, 277.8812705215497, 114.31068632253404, True, False),
        (920, 179.63227937544565, 799, 846.5500000000002, 179.63227937544565, 818.3810039315248, True, False),
        (310, 256.0859690817996, 259, 284.1250000000001, 256.0859690817996, 296.0136486025557, True, False),
        (283, 284.61004953199506, 190, 264.7875, 284.61004953199506, 300.50420551489276, True, False),
    ], [199, 206, 283, 310, 920]),
    ("random", 1.0, 4, 120, [
        (99, -207.42854649358856, 147, 24.75, -207.42854649358856, 123.90026748165837, True, False),
        (65, -68.18780074252813, 93, 16.25, -68.18780074252813, -28.418842829370988, True, False),
        (88, -41.79932169772441, 128, 22.0, -41.79932169772442, -12.670210059266537, True, False),
        (100, -223.94634903522376, 161, 25.0, -223.9463490352238, 28.23493664781563, True, False),
        (61, -55.61230545792913, 86, 15.25, -55.61230545792913, -1.8654208885272965, True, False),
    ], [65, 88, 99, 100, 61]),
]


@pytest.mark.parametrize("policy, epsilon, n_envs, max_steps, episodes, ended", RUN_EPISODES_PINS,
                         ids=[f"{p[0]}-{p[1]}" for p in RUN_EPISODES_PINS])
def test_run_episodes_pinned(policy, epsilon, n_envs, max_steps, episodes, ended):
    from rlformulate.collect.rollout import HeuristicPolicy, UniformPolicy, run_episodes

    seen = []
    logs = run_episodes({"heuristic": HeuristicPolicy, "random": UniformPolicy}[policy](), epsilon,
                        episode_seeds(3, 9, n=5), max_episode_steps=max_steps, n_envs=n_envs,
                        on_episode_end=lambda log: seen.append(log.length))
    assert [(log.length, log.episode_return, int(log.actions.sum()), float(log.probs.sum()),
             float(log.components.sum()), float(log.observations.astype(np.float64).sum()), log.terminated,
             log.truncated) for log in logs] == episodes
    assert seen == ended
