"""Policy references: the good and bad policies of a reward study, named by a string.

- ``random``: uniform over the actions; sees no features.
- ``constant:<action>``: the same action in every state (MATB's ``constant:0`` is no automation);
  sees no features.
- ``checkpoint:<name>``: a data-collection checkpoint ``<dataset dir>/policies/<name>.d3``; it sees
  the dataset's base features in table order (or those listed in ``<name>.json``, if present).
  The file is loaded only when its sha256 is known from before: the collector records it in
  ``<dataset dir>/collect.json`` when it saves the checkpoint; a checkpoint no collector recorded
  (one placed by hand) must be named with its hash, ``checkpoint:<name>@sha256:<64 hex digits>``.
- ``models:/<name>@<alias>`` or ``models:/<name>/<version>``: a policy registered in MLflow
  (``<study>-policy@champion``, or ``@best-trained``: the best trained candidate, also when a
  random baseline won); its ``policy.json`` names its features.
- ``study:<study-dir>/<candidate>``: a finished candidate of a state-space study, the
  ``policy_dir`` in ``<study-dir>/result.json`` (``<study-dir>`` absolute or relative to the
  working directory).
- ``train:<name>``: trained by the reward study itself (CQL on its state space; see
  ``rlformulate.studies.reward``).

A resolved reference is a :class:`PolicyHandle`: plain data (a ``.d3`` path and the features the
policy sees), safe to pass between tasks. :func:`load_policy` turns it into an object with
``predict((B, dim)) -> (B,)`` and ``impl.predict_best_action`` (what d3rlpy's FQE calls), and
:func:`policy_index` gives its columns inside a study's state space for ``ProjectedPolicy``.
"""

from __future__ import annotations

import json
import re
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from rlformulate import tracking
from rlformulate.config.collect import POLICY_FILES
from rlformulate.config.load import ConfigError
from rlformulate.config.sections import DatasetConfig, TableSchemaConfig
from rlformulate.files import file_sha256

Kind = Literal["random", "constant", "checkpoint", "models", "study", "train"]
FORMS = ("'random', 'constant:<action>', 'checkpoint:<name>[@sha256:<hex>]', 'models:/<name>@<alias>', "
         "'study:<study-dir>/<candidate>' or 'train:<name>'")
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_SHA256 = re.compile(r"^sha256:[0-9a-f]{64}$")


@dataclass(frozen=True)
class PolicyReference:
    text: str
    kind: Kind
    target: str = ""  # checkpoint/train name, model URI, or study directory
    candidate: str = ""  # study: the candidate's name
    sha256: str = ""  # checkpoint: the hash the reference names ("sha256:<hex>"), if it names one


def parse_reference(text: str) -> PolicyReference:
    """Parse a reference string. Raises ValueError naming the reference and what is wrong."""
    text = str(text).strip()
    if text == "random":
        return PolicyReference(text, "random")
    scheme, sep, rest = text.partition(":")
    if not sep or scheme not in ("constant", "checkpoint", "models", "study", "train"):
        raise ValueError(f"policy reference {text!r}: unknown form; expected {FORMS}")
    if scheme == "constant":
        if not re.fullmatch(r"[0-9]+", rest):
            raise ValueError(f"policy reference {text!r}: constant: needs an action index like constant:0")
        return PolicyReference(text, "constant", str(int(rest)))
    if scheme in ("checkpoint", "train"):
        name, at, digest = rest.partition("@") if scheme == "checkpoint" else (rest, "", "")
        if not _NAME.match(name):
            raise ValueError(f"policy reference {text!r}: {scheme}: needs a name like {scheme}:best")
        if at and not _SHA256.match(digest):
            raise ValueError(f"policy reference {text!r}: the hash after '@' must be 'sha256:' and 64 lowercase hex "
                             f"digits, as `sha256sum` prints them")
        return PolicyReference(text, scheme, name, sha256=digest)
    if scheme == "models":
        model = rest.removeprefix("/")
        if not rest.startswith("/") or not re.match(r"^[^@/]+(@[^@/]+|/\d+)$", model):
            raise ValueError(f"policy reference {text!r}: expected models:/<name>@<alias> or models:/<name>/<version>")
        return PolicyReference(text, "models", text)
    study_dir, slash, candidate = rest.rpartition("/")
    if not slash or not study_dir or not candidate:
        raise ValueError(f"policy reference {text!r}: expected study:<study-dir>/<candidate>")
    return PolicyReference(text, "study", study_dir, candidate)


@dataclass(frozen=True)
class PolicyHandle:
    """A resolved policy: where its weights are and which features it sees, in order."""

    reference: str
    kind: Kind
    path: str | None  # the .d3 file; None for random and constant
    features: tuple[str, ...]
    action_size: int
    derived: tuple[dict, ...] = ()  # specs of the derived features among ``features``
    fingerprint: str = "random"  # sha256 of the .d3 file ("random", "constant:<action>" for those)
    source: dict = field(default_factory=dict)  # where it came from (model version, study, training)

    def to_dict(self) -> dict:
        return {**asdict(self), "features": list(self.features), "derived": list(self.derived)}

    @classmethod
    def from_dict(cls, d: dict) -> PolicyHandle:
        return cls(**{**d, "features": tuple(d["features"]), "derived": tuple(d.get("derived", ()))})


PICKLE_NOTE = "policy files are pickles, so one is loaded only when it is the file that was saved"


def _recorded_sha256(reference: str, d3: Path, recorded: str | None, record: Path | None = None) -> str:
    """The sha256 ``record`` (``policy.json``) holds from when ``d3`` was saved, checked against the file. Raises
    ConfigError."""
    if not recorded:
        raise ConfigError(f"policy reference {reference!r}: {record or d3.parent / 'policy.json'} records no sha256 "
                          f"of {d3.name} (saved by an older version?); {PICKLE_NOTE}: run what made it again")
    actual = file_sha256(d3)
    if actual != recorded:
        raise ConfigError(f"policy reference {reference!r}: {d3} has {actual}, but {recorded} was recorded when it "
                          f"was saved; the file has changed since, and {PICKLE_NOTE}")
    return actual


def random_handle(reference: str, action_size: int) -> PolicyHandle:
    return PolicyHandle(reference, "random", None, (), int(action_size))


def _checked(handle: PolicyHandle) -> PolicyHandle:
    """Load the weights once to check they match the declared features and actions."""
    algo = load_policy(handle)
    shape = tuple(algo.impl.observation_shape)
    if shape != (len(handle.features),):
        raise ConfigError(
            f"policy reference {handle.reference!r}: {handle.path} takes observations of shape {shape}, "
            f"but it is declared to see {len(handle.features)} features {list(handle.features)}"
        )
    if int(algo.impl.action_size) != handle.action_size:
        raise ConfigError(
            f"policy reference {handle.reference!r}: {handle.path} has {algo.impl.action_size} actions; "
            f"the dataset has {handle.action_size}"
        )
    return handle


def handle_from_policy_dir(reference: str, kind: Kind, policy_dir: Path, action_size: int,
                           source: dict | None = None) -> PolicyHandle:
    """A policy saved as ``policy.d3`` + ``policy.json`` (``study.save_policy``, the registry)."""
    policy_dir = Path(policy_dir)
    meta_path = policy_dir / "policy.json"
    if not meta_path.is_file():
        raise ConfigError(f"policy reference {reference!r}: {meta_path} does not exist")
    meta = json.loads(meta_path.read_text())
    if meta.get("policy") == "random":  # a state-space study's random baseline
        return random_handle(reference, action_size)
    d3 = policy_dir / "policy.d3"
    if not d3.is_file():
        raise ConfigError(f"policy reference {reference!r}: {d3} does not exist")
    handle = PolicyHandle(reference, kind, str(d3.resolve()), tuple(meta["features"]), int(meta["action_size"]),
                          tuple(meta.get("derived", ())), _recorded_sha256(reference, d3, meta.get("sha256")),
                          dict(source or {}))
    if handle.action_size != action_size:
        raise ConfigError(f"policy reference {reference!r}: it has {handle.action_size} actions; "
                          f"the dataset has {action_size}")
    return _checked(handle)


def checkpoint_path(ref: PolicyReference, dataset_path: Path) -> Path:
    return Path(dataset_path).parent / "policies" / f"{ref.target}.d3"


_UNRECORDED = object()


def _collector_sha256(path: Path, name: str):
    """The sha256 the collector recorded in ``collect.json`` when it saved checkpoint ``name`` (None if that record
    has none: an older collector); ``_UNRECORDED`` for a checkpoint no collector record names (one placed by hand)."""
    record = path.parent.parent / "collect.json"
    if not record.is_file():
        return _UNRECORDED
    saved = ((json.loads(record.read_text()).get("ddqn") or {}).get("checkpoints") or {}).get(name)
    return _UNRECORDED if saved is None else saved.get("sha256")


def _checkpoint_sha256(ref: PolicyReference, path: Path) -> str:
    """The checkpoint's sha256, known from before it is loaded: the collector's record and the hash the reference
    names, each checked against the file. A checkpoint with neither is refused. Raises ConfigError."""
    recorded = _collector_sha256(path, ref.target)
    if recorded is _UNRECORDED and not ref.sha256:
        raise ConfigError(
            f"policy reference {ref.text!r}: no collector recorded the sha256 of {path} (no entry for "
            f"{ref.target!r} in {path.parent.parent / 'collect.json'}), and {PICKLE_NOTE}; if you trust the file, "
            f"name its hash in the reference: 'checkpoint:{ref.target}@sha256:<hex>' (`sha256sum {path}`)")
    actual = (file_sha256(path) if recorded is _UNRECORDED
              else _recorded_sha256(ref.text, path, recorded, path.parent.parent / "collect.json"))
    if ref.sha256 and actual != ref.sha256:
        raise ConfigError(f"policy reference {ref.text!r}: {path} has {actual}, not the {ref.sha256} the reference "
                          f"names; {PICKLE_NOTE}")
    return actual


def study_candidate_dir(ref: PolicyReference) -> Path:
    """The candidate's ``policy_dir`` from ``<study-dir>/result.json``. Raises ConfigError."""
    result_path = Path(ref.target) / "result.json"
    if not result_path.is_file():
        raise ConfigError(f"policy reference {ref.text!r}: {result_path} does not exist; run that study first")
    result = json.loads(result_path.read_text())
    entry = next((c for c in result.get("candidates", []) if c["name"] == ref.candidate), None)
    if entry is None:
        names = [c["name"] for c in result.get("candidates", [])]
        raise ConfigError(f"policy reference {ref.text!r}: study {result.get('study')!r} has no candidate "
                          f"{ref.candidate!r}; it has {names}")
    if entry["status"] != "finished" or not entry.get("policy_dir"):
        raise ConfigError(f"policy reference {ref.text!r}: candidate {ref.candidate!r} did not finish "
                          f"(status {entry['status']!r}); rerun that study")
    return Path(entry["policy_dir"])


def resolve_reference(
    text: str,
    dataset,  # LoggedDataset
    tracking_uri: str | None = None,
    download_dir: Path | None = None,
) -> PolicyHandle:
    """Resolve every form except ``train:`` (the reward study trains those). Raises ConfigError."""
    ref = parse_reference(text)
    action_size = dataset.schema.action_size
    if ref.kind == "random":
        return random_handle(text, action_size)
    if ref.kind == "constant":
        if int(ref.target) >= action_size:
            raise ConfigError(f"policy reference {text!r}: action {ref.target} is not one of the dataset's "
                              f"{action_size} actions (0 to {action_size - 1})")
        return PolicyHandle(text, "constant", None, (), action_size, (), f"constant:{ref.target}",
                            {"action": int(ref.target)})
    if ref.kind == "checkpoint":
        path = checkpoint_path(ref, dataset.path)
        if not path.is_file():
            raise ConfigError(f"policy reference {text!r}: no checkpoint {path}; the dataset directory has "
                              f"{sorted(p.stem for p in path.parent.glob('*.d3'))}")
        sidecar = path.with_suffix(".json")
        features = json.loads(sidecar.read_text())["features"] if sidecar.is_file() else dataset.feature_names
        fingerprint = _checkpoint_sha256(ref, path)
        return _checked(PolicyHandle(text, "checkpoint", str(path.resolve()), tuple(features), action_size,
                                     (), fingerprint, {"checkpoint": str(path)}))
    if ref.kind == "study":
        policy_dir = study_candidate_dir(ref)
        return handle_from_policy_dir(text, "study", policy_dir, action_size, {"study_dir": ref.target})
    if ref.kind == "models":
        if not tracking_uri:
            raise ConfigError(f"policy reference {text!r}: needs an MLflow tracking URI")
        dst = Path(download_dir or tempfile.mkdtemp(prefix="rlformulate-policy-"))
        try:
            policy_dir = tracking.download_policy(tracking_uri, text, dst)
        except LookupError as exc:
            hint = ""
            if text.endswith("@champion"):
                hint = (f"; a study registers its champion only when a trained candidate wins (a winning random "
                        f"baseline registers none, but its best trained candidate is "
                        f"'{text.removesuffix('@champion')}@best-trained'): run the study first, or name a "
                        f"candidate with 'study:<study-dir>/<candidate>'")
            raise ConfigError(f"policy reference {text!r}: {exc}{hint}") from None
        return handle_from_policy_dir(text, "models", policy_dir, action_size, {"tracking_uri": tracking_uri})
    raise ValueError(f"policy reference {text!r}: train: references are resolved by the reward study")


def load_policy(handle: PolicyHandle, seed: int = 0):
    """The policy object: a d3rlpy algorithm, ``RandomPolicy`` for ``random``, ``ConstantPolicy`` for ``constant:``."""
    from rlformulate.policies.wrappers import ConstantPolicy, RandomPolicy  # torch: loaded with a policy, not a config

    if handle.kind == "constant":
        return ConstantPolicy(handle.source["action"], handle.action_size)
    if handle.path is None:
        return RandomPolicy(handle.action_size, seed)
    import d3rlpy

    actual = file_sha256(handle.path)  # checked before unpickling: the file may have changed since it was resolved
    if actual != handle.fingerprint:
        raise ConfigError(f"policy reference {handle.reference!r}: {handle.path} has {actual}, but it was resolved "
                          f"as {handle.fingerprint}; {PICKLE_NOTE}")
    return d3rlpy.load_learnable(handle.path, device="cpu:0")


def policy_index(handle: PolicyHandle, space) -> np.ndarray:
    """Positions of the policy's features among ``space.columns``, shape (n_features,). Raises ConfigError."""
    pos = {c: i for i, c in enumerate(space.columns)}
    missing = [f for f in handle.features if f not in pos]
    if missing:
        raise ConfigError(f"policy reference {handle.reference!r}: it sees features {missing} that the study's "
                          f"state space {space.name!r} {space.columns} does not have; add them to `state`")
    declared = {d.name: d.spec.model_dump() for d in space.derived}
    for spec in handle.derived:
        if declared.get(spec["name"]) != spec:
            raise ConfigError(f"policy reference {handle.reference!r}: derived feature {spec['name']!r} is "
                              f"declared differently in `state`; declare it as {spec}")
    return np.array([pos[f] for f in handle.features], dtype=np.int64)


def check_reference(field: str, text: str, dataset: DatasetConfig, schema: TableSchemaConfig, space) -> None:
    """Reject a policy reference that can already be seen to fail: raises ConfigError naming ``field``.

    A collector checkpoint must be one the collector saves; a checkpoint next to a user's file must
    have its sha256 named in the reference (and match it); a study candidate must exist and see
    only features of ``space``. Other references (``models:/``, ``random``, ``train:``) are
    resolved when the study runs.
    """
    ref = parse_reference(text)
    if ref.kind == "checkpoint" and dataset.source == "lunarlander":
        saved = sorted(POLICY_FILES) if dataset.collect.needs_ddqn else []
        if ref.target not in saved:
            raise ConfigError(f"{field}: policy reference {ref.text!r}: the collector saves checkpoints {saved}"
                              + ("" if saved else " (add a ddqn_* behaviour to dataset.collect.behavior)"))
    elif ref.kind == "checkpoint" and dataset.source == "file" and dataset.path is not None:
        path = checkpoint_path(ref, Path(dataset.path))  # next to the user's file, known before it is read
        if path.is_file():
            try:
                _checkpoint_sha256(ref, path)
            except ConfigError as exc:
                raise ConfigError(f"{field}: {exc}") from None
    elif ref.kind == "study":
        try:
            policy_index(handle_from_policy_dir(ref.text, "study", study_candidate_dir(ref), schema.action_size), space)
        except ConfigError as exc:
            raise ConfigError(f"{field}: {exc}") from None
