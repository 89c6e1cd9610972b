"""What each task hands on to the next: small frozen dataclasses of plain fields, safe to pickle.

Prefect persists a candidate task's return value (``persist_result=True``) and hands it back on a
rerun (a ``Cached`` state); worker processes and Dask workers return theirs pickled. So every field
here is plain data: strings, numbers, JSON dicts, or the library's own frozen dataclasses.

Types the library makes live in the library and are returned as they are:
``rlformulate.runs.execution.StudySession`` (the ``open-*`` tasks) and
``rlformulate.policies.references.PolicyHandle`` (``resolve-rl-agent``). The rest wrap what a
library function returns as a dict, which ``result.json`` records unchanged:

| task | returns |
|---|---|
| ``collect-dataset`` | :class:`DatasetFile` |
| ``train-candidate`` | :class:`TrainedCandidate` |
| ``prepare-policies`` | :class:`PolicyPair` (pi+ and pi-, each a :class:`PreparedPolicy`) |
| ``prepare-behavior`` | :class:`BehaviorProbabilities` |
| ``train-rung`` | :class:`RungRecord` |
| ``assess-candidate``, ``evaluate-reward``, ``evaluate-policy``, ``run-session`` | :class:`CandidateEntry` |
| ``record-*`` | :class:`RecordedResult` |
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace

from rlformulate.policies.references import PolicyHandle


@dataclass(frozen=True)
class DatasetFile:
    """The logged table on the flow's disk, collected (or found) once per collect config."""

    path: str


@dataclass(frozen=True)
class TrainedCandidate:
    """The first half of a state-space candidate: its saved policy, and the child run that stays open for the second."""

    policy_dir: str
    train_seconds: float
    mlflow_run_id: str | None

    def to_dict(self) -> dict:
        """As ``state_space.assess_in_child_run`` takes it."""
        return asdict(self)


@dataclass(frozen=True)
class RungRecord:
    """One rung of a search candidate: its score, checkpoint, child run and steps spent (``state_space.rungs``);
    at the last rung also its ``result.json`` entry."""

    record: dict


@dataclass(frozen=True)
class PreparedPolicy:
    """One policy of a reward study's pair: where it is, and its ground truth (None when rollouts are off)."""

    handle: PolicyHandle
    ground_truth: dict | None


@dataclass(frozen=True)
class PolicyPair:
    """pi+ (``good``) and pi- (``bad``) of a reward study, resolved or trained once (``reward.prepare_policies``)."""

    good: PreparedPolicy
    bad: PreparedPolicy

    @classmethod
    def from_dict(cls, policies: dict) -> PolicyPair:
        """From ``reward.prepare_policies``'s ``{role: {"handle": PolicyHandle dict, "ground_truth": dict | None}}``."""
        return cls(**{role: PreparedPolicy(PolicyHandle.from_dict(p["handle"]), p["ground_truth"])
                      for role, p in policies.items()})

    def to_dict(self) -> dict:
        """As the library takes it and ``result.json`` records it (``policies``)."""
        return {role: {"handle": p.handle.to_dict(), "ground_truth": p.ground_truth}
                for role, p in (("good", self.good), ("bad", self.bad))}

    def paths(self) -> list[str | None]:
        """The policies' files (None for random and constant ones)."""
        return [self.good.handle.path, self.bad.handle.path]

    def with_paths(self, local) -> PolicyPair:
        """The pair with each file at ``local(path)``: where this machine finds it."""
        def moved(p: PreparedPolicy) -> PreparedPolicy:
            return replace(p, handle=replace(p.handle, path=p.handle.path and local(p.handle.path)))

        return PolicyPair(moved(self.good), moved(self.bad))


@dataclass(frozen=True)
class BehaviorProbabilities:
    """mu(a_t | s_t) of every logged row, saved once per study (``ope_quality.prepare_behavior``).

    ``info`` is that function's handle (``source``, ``path``, ``key``, ``log_loss``, ...), as
    ``result.json`` records it under ``behavior``.
    """

    info: dict

    @property
    def path(self) -> str | None:
        """The ``.npy`` file of the probabilities, (N,)."""
        return self.info.get("path")

    def at(self, path: str | None) -> BehaviorProbabilities:
        """The same probabilities, read from ``path`` (a worker's copy)."""
        return BehaviorProbabilities({**self.info, "path": path})


@dataclass(frozen=True)
class CandidateEntry:
    """A finished candidate's ``result.json`` entry (its name, status, MLflow run, estimates, ...), as a JSON dict."""

    entry: dict


@dataclass(frozen=True)
class RecordedResult:
    """The study's ``result.json``, as written into ``study_dir`` and recorded on the MLflow parent run."""

    result: dict
    study_dir: str
