"""Policy references: the parser, and resolution of every form against real saved policies."""

import hashlib
import json

import numpy as np
import pytest
import torch

from rlformulate.config.load import ConfigError
from rlformulate.config.sections import CandidateConfig
from rlformulate.formulation.spaces import build_space
from rlformulate.policies.references import (
    PolicyHandle,
    load_policy,
    parse_reference,
    policy_index,
    resolve_reference,
)
from rlformulate.policies.wrappers import ProjectedPolicy, RandomPolicy

GROUPS = {"g1": ["a", "b"], "g2": ["c"]}  # the `dataset` fixture's feature groups


def saved_algo(path, obs_dim=3, action_size=4):
    """An untrained d3rlpy DiscreteCQL with built networks, saved as a .d3 file."""
    import d3rlpy
    from d3rlpy.models.encoders import VectorEncoderFactory

    algo = d3rlpy.algos.DiscreteCQLConfig(encoder_factory=VectorEncoderFactory([8])).create(device="cpu:0")
    algo.create_impl((obs_dim,), action_size)
    path.parent.mkdir(parents=True, exist_ok=True)
    algo.save(str(path))
    return algo


def sha(path):
    return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize("text, kind, target, candidate", [
    ("random", "random", "", ""),
    ("constant:0", "constant", "0", ""),
    ("constant:3", "constant", "3", ""),
    ("checkpoint:ddqn_best", "checkpoint", "ddqn_best", ""),
    ("checkpoint:mine@sha256:" + "0a" * 32, "checkpoint", "mine", ""),
    ("train:worst", "train", "worst", ""),
    ("models:/lunarlander-state-space-policy@champion", "models", "models:/lunarlander-state-space-policy@champion", ""),
    ("models:/p/3", "models", "models:/p/3", ""),
    ("study:outputs/lunarlander-state-space/S_orig", "study", "outputs/lunarlander-state-space", "S_orig"),
    ("study:/abs/dir/S_less", "study", "/abs/dir", "S_less"),
])
def test_parse(text, kind, target, candidate):
    ref = parse_reference(text)
    assert (ref.kind, ref.target, ref.candidate, ref.text) == (kind, target, candidate, text)


@pytest.mark.parametrize("text, message", [
    ("best", "unknown form"),
    ("constant:", "needs an action index"),
    ("constant:-1", "needs an action index"),
    ("constant:none", "needs an action index"),
    ("constant:\u00b2", "needs an action index"),  # a digit to str.isdigit, not to int()
    ("checkpoint:", "needs a name"),
    ("checkpoint:@sha256:" + "0" * 64, "needs a name"),
    ("checkpoint:mine@", "64 lowercase hex digits"),
    ("checkpoint:mine@" + "0" * 64, "64 lowercase hex digits"),  # no 'sha256:'
    ("checkpoint:mine@sha256:" + "0" * 63, "64 lowercase hex digits"),
    ("checkpoint:mine@sha256:" + "A" * 64, "64 lowercase hex digits"),
    ("train:best@sha256:" + "0" * 64, "needs a name"),  # train: policies are trained here, never named by hash
    ("train:a b", "needs a name"),
    ("models:/p", "expected models:/<name>@<alias>"),
    ("models:p@champion", "expected models:/<name>@<alias>"),
    ("study:S_orig", "expected study:<study-dir>/<candidate>"),
    ("study:dir/", "expected study:<study-dir>/<candidate>"),
])
def test_parse_rejects_with_the_reference_named(text, message):
    with pytest.raises(ValueError, match=message) as err:
        parse_reference(text)
    assert repr(text) in str(err.value)


def test_random(dataset):
    handle = resolve_reference("random", dataset)
    assert (handle.kind, handle.path, handle.features, handle.action_size) == ("random", None, (), 4)
    space = build_space(CandidateConfig(name="S", groups=["g1", "g2"]), GROUPS, 0)
    policy = ProjectedPolicy(load_policy(handle, seed=0), policy_index(handle, space))
    assert isinstance(policy.algo, RandomPolicy)
    actions = policy.predict(np.zeros((4000, 3), np.float32))
    assert set(actions.tolist()) == {0, 1, 2, 3}
    assert policy.impl.predict_best_action(torch.zeros(5, 3)).shape == (5,)


def test_constant_takes_its_action_in_every_state_and_names_an_action_out_of_range(dataset):
    handle = resolve_reference("constant:2", dataset)
    assert (handle.kind, handle.path, handle.features, handle.fingerprint) == ("constant", None, (), "constant:2")
    assert PolicyHandle.from_dict(handle.to_dict()) == handle  # plain data between tasks
    space = build_space(CandidateConfig(name="S", groups=["g1", "g2"]), GROUPS, 0)
    policy = ProjectedPolicy(load_policy(handle), policy_index(handle, space))
    np.testing.assert_array_equal(policy.predict(np.random.default_rng(0).normal(size=(50, 3)).astype(np.float32)),
                                  np.full(50, 2))
    assert policy.impl.predict_best_action(torch.zeros(5, 3)).tolist() == [2] * 5
    probs = policy.algo.target_action_probs(torch.zeros(3, 3))  # FQE's expected target: one-hot
    assert probs.tolist() == [[0.0, 0.0, 1.0, 0.0]] * 3
    with pytest.raises(ConfigError, match=r"'constant:4'.*action 4 is not one of the dataset's 4 actions \(0 to 3\)"):
        resolve_reference("constant:4", dataset)


def test_parse_keeps_the_named_hash():
    assert parse_reference("checkpoint:mine@sha256:" + "0a" * 32).sha256 == "sha256:" + "0a" * 32
    assert parse_reference("checkpoint:mine").sha256 == ""


def test_checkpoint_sees_the_dataset_features_and_projects(dataset):
    path = dataset.path.parent / "policies" / "ddqn_best.d3"
    algo = saved_algo(path)
    handle = resolve_reference(f"checkpoint:ddqn_best@{sha(path)}", dataset)
    assert handle.features == ("a", "b", "c") and handle.path == str(path.resolve())
    assert handle.fingerprint == sha(path)
    assert PolicyHandle.from_dict(json.loads(json.dumps(handle.to_dict()))) == handle  # survives a task boundary
    # the study's space orders the columns differently: the policy still gets (a, b, c)
    space = build_space(CandidateConfig(name="S", features=["c", "a", "b"]), GROUPS, 0)
    index = policy_index(handle, space)
    np.testing.assert_array_equal(index, [1, 2, 0])
    x = np.random.default_rng(0).normal(size=(6, 3)).astype(np.float32)  # columns (c, a, b)
    loaded = ProjectedPolicy(load_policy(handle), index)
    np.testing.assert_array_equal(loaded.predict(x), algo.predict(x[:, [1, 2, 0]]))


def test_checkpoint_errors(dataset):
    avg = dataset.path.parent / "policies" / "ddqn_avg.d3"
    saved_algo(avg)
    with pytest.raises(ConfigError, match=r"'checkpoint:ddqn_best': no checkpoint .*ddqn_best.d3.*\['ddqn_avg'\]"):
        resolve_reference("checkpoint:ddqn_best", dataset)
    wide = dataset.path.parent / "policies" / "wide.d3"
    saved_algo(wide, obs_dim=5)
    with pytest.raises(ConfigError, match=r"'checkpoint:wide@sha256:[0-9a-f]{64}'.*shape \(5,\).*3 features"):
        resolve_reference(f"checkpoint:wide@{sha(wide)}", dataset)
    handle = resolve_reference(f"checkpoint:ddqn_avg@{sha(avg)}", dataset)
    small = build_space(CandidateConfig(name="S_less", features=["a", "b"]), GROUPS, 0)
    with pytest.raises(ConfigError, match=r"'checkpoint:ddqn_avg@sha256:[0-9a-f]{64}': it sees features \['c'\]"):
        policy_index(handle, small)
    with pytest.raises(ValueError, match="resolved by the reward study"):
        resolve_reference("train:best", dataset)


def _study(tmp_path, candidates):
    study_dir = tmp_path / "outputs" / "ss"
    study_dir.mkdir(parents=True)
    (study_dir / "result.json").write_text(json.dumps({"study": "ss", "candidates": candidates}))
    return study_dir


def _policy_dir(path, features):
    saved_algo(path / "policy.d3", obs_dim=len(features))
    (path / "policy.json").write_text(json.dumps({"features": features, "derived": [], "action_size": 4,
                                                  "sha256": sha(path / "policy.d3")}))  # as save_policy records it
    return path


def test_study_candidate(dataset, tmp_path):
    pdir = _policy_dir(tmp_path / "p" / "S_less", ["b", "c"])
    study_dir = _study(tmp_path, [
        {"name": "S_less", "status": "finished", "policy_dir": str(pdir)},
        {"name": "S_more", "status": "failed", "policy_dir": None},
    ])
    handle = resolve_reference(f"study:{study_dir}/S_less", dataset)
    assert handle.kind == "study" and handle.features == ("b", "c") and handle.fingerprint == sha(pdir / "policy.d3")
    space = build_space(CandidateConfig(name="S", groups=["g1", "g2"]), GROUPS, 0)
    np.testing.assert_array_equal(policy_index(handle, space), [1, 2])
    with pytest.raises(ConfigError, match=r"has no candidate 'S_x'; it has \['S_less', 'S_more'\]"):
        resolve_reference(f"study:{study_dir}/S_x", dataset)
    with pytest.raises(ConfigError, match="'S_more' did not finish"):
        resolve_reference(f"study:{study_dir}/S_more", dataset)
    with pytest.raises(ConfigError, match="result.json does not exist; run that study first"):
        resolve_reference(f"study:{tmp_path}/nothing/S_less", dataset)


def test_registered_model(dataset, tmp_path):
    from rlformulate import tracking

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    exp = tracking.get_or_create_experiment(uri, "ss", (tmp_path / "art").as_uri())
    run = tracking.start_run(uri, exp, "ss/S_orig/0", tags={})
    pdir = _policy_dir(tmp_path / "p" / "S_orig", ["a", "b", "c"])
    tracking.register_policy(uri, run, pdir, "ss-policy")
    handle = resolve_reference("models:/ss-policy@champion", dataset, uri, tmp_path / "downloads")
    assert handle.kind == "models" and handle.features == ("a", "b", "c")
    assert handle.fingerprint == sha(pdir / "policy.d3")  # the registered weights, byte for byte
    assert handle.path.startswith(str(tmp_path / "downloads"))
    assert resolve_reference("models:/ss-policy/1", dataset, uri, tmp_path / "d2").fingerprint == handle.fingerprint
    with pytest.raises(ConfigError, match=r"'models:/ss-policy@prod': not in the model registry"):
        resolve_reference("models:/ss-policy@prod", dataset, uri, tmp_path / "d3")


def test_a_collected_checkpoint_is_checked_against_the_sha256_its_collector_recorded(dataset):
    path = dataset.path.parent / "policies" / "ddqn_best.d3"
    saved_algo(path)
    record = dataset.path.parent / "collect.json"
    record.write_text(json.dumps({"ddqn": {"checkpoints": {"ddqn_best": {"path": "policies/ddqn_best.d3",
                                                                          "sha256": sha(path)}}}}))
    assert resolve_reference("checkpoint:ddqn_best", dataset).fingerprint == sha(path)
    path.write_bytes(path.read_bytes() + b"\0")  # changed since the collector saved it
    with pytest.raises(ConfigError, match=r"'checkpoint:ddqn_best'.*was recorded when it was saved"):
        resolve_reference("checkpoint:ddqn_best", dataset)
    record.write_text(json.dumps({"ddqn": {"checkpoints": {"ddqn_best": {"path": "policies/ddqn_best.d3"}}}}))
    with pytest.raises(ConfigError, match=r"records no sha256"):  # an older collector's record
        resolve_reference("checkpoint:ddqn_best", dataset)


class _Planted:
    """Unpickling this touches a file: what a planted pickle could do instead."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (type(self.marker).touch, (self.marker,))


def test_a_checkpoint_no_collector_recorded_is_refused_unless_the_reference_names_its_sha256(dataset, tmp_path):
    import pickle

    path = dataset.path.parent / "policies" / "mine.d3"
    marker = tmp_path / "unpickled"
    path.parent.mkdir(parents=True)
    path.write_bytes(pickle.dumps(_Planted(marker)))  # placed by hand: no collect.json names it
    with pytest.raises(ConfigError, match=r"'checkpoint:mine': no collector recorded the sha256 of .*mine.d3.*"
                                          r"'checkpoint:mine@sha256:<hex>' \(`sha256sum .*mine.d3`\)"):
        resolve_reference("checkpoint:mine", dataset)
    record = dataset.path.parent / "collect.json"  # a collector record that names other checkpoints only
    record.write_text(json.dumps({"ddqn": {"checkpoints": {"ddqn_best": {"path": "policies/ddqn_best.d3",
                                                                          "sha256": "sha256:" + "0" * 64}}}}))
    with pytest.raises(ConfigError, match="no collector recorded the sha256"):
        resolve_reference("checkpoint:mine", dataset)
    wrong = "sha256:" + "0" * 64
    with pytest.raises(ConfigError, match=rf"has {sha(path)}, not the {wrong} the reference names"):
        resolve_reference(f"checkpoint:mine@{wrong}", dataset)
    assert not marker.exists()  # nothing was unpickled
    saved_algo(path)  # a real policy, vouched for by its hash
    assert resolve_reference(f"checkpoint:mine@{sha(path)}", dataset).fingerprint == sha(path)


def test_a_named_hash_must_also_match_a_collected_checkpoint(dataset):
    path = dataset.path.parent / "policies" / "ddqn_best.d3"
    saved_algo(path)
    (dataset.path.parent / "collect.json").write_text(json.dumps(
        {"ddqn": {"checkpoints": {"ddqn_best": {"path": "policies/ddqn_best.d3", "sha256": sha(path)}}}}))
    assert resolve_reference(f"checkpoint:ddqn_best@{sha(path)}", dataset).fingerprint == sha(path)
    with pytest.raises(ConfigError, match="the reference names"):
        resolve_reference("checkpoint:ddqn_best@sha256:" + "1" * 64, dataset)


def test_a_run_naming_an_unrecorded_checkpoint_next_to_a_users_file_exits_2_and_writes_nothing(
        tmp_path, monkeypatch, capsys):
    import pickle

    from tests.data.test_user_file_rejected import run_rejected
    from tests.own_logs import sessions_frame, write_kind_config

    marker = tmp_path / "unpickled"
    policies = tmp_path / "policies"
    policies.mkdir()
    (policies / "mine.d3").write_bytes(pickle.dumps(_Planted(marker)))
    config = write_kind_config(tmp_path, sessions_frame(), "ope_quality",
                               policies=[{"name": "random", "reference": "random"},
                                         {"name": "mine", "reference": "checkpoint:mine"}],
                               truth={"values": {"random": 0.0, "mine": 1.0}})
    err = run_rejected(tmp_path, monkeypatch, capsys, config)
    assert "policies[1].reference: policy reference 'checkpoint:mine': no collector recorded the sha256" in err
    assert "'checkpoint:mine@sha256:<hex>'" in err
    assert not marker.exists()
