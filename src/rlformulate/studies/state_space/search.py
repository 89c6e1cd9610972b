"""Successive halving over a state-space study's candidates, with Optuna doing the bookkeeping (no Prefect here).

One Optuna trial per candidate: the candidates are enqueued (``study.enqueue_trial``) and asked for
(``study.ask``, ``trial.suggest_categorical("candidate", ...)``), so each trial *is* one candidate.
After each rung the candidate's score is reported (``trial.report(score, steps)``); once every
candidate of the rung has reported, ``trial.should_prune()`` asks the pruner
(``SuccessiveHalvingPruner`` or ``HyperbandPruner``) who trains on. A pruned trial is told PRUNED;
a candidate through the last rung is told COMPLETE with its full assessment's score.

Decisions are taken after the rung's barrier, in a seeded order: Optuna's pruners are asynchronous
(a trial is compared with the trials that reached its rung before it), so the order is fixed for a
seed and the study gives the same survivors at every run.

Everything the search decided lives in Optuna's RDB storage: intermediate values, the PRUNED and
COMPLETE states, and per trial the checkpoint of each rung, the MLflow child run and the steps spent
(user attributes). ``rlformulate rerun`` opens the same storage: a rung already reported is not
trained again, and a decision taken stands. The last rung's entry (``result.json``'s) is kept as
``<study_dir>/search/<candidate>.json``.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np

from rlformulate.config.search import STORAGE_ENV
from rlformulate.files import contained, write_atomic
from rlformulate.studies.state_space.config import StudyConfig
from rlformulate.studies.state_space.rungs import rung_steps

PRUNED_TAG = "rlformulate.pruned_at_rung"
"""Child-run tag of a pruned candidate: the rung (0-based) after which it stopped; its steps are ``rlformulate.pruned_at_steps``."""


def storage_url(cfg: StudyConfig, study_dir: Path) -> str:
    """``search.storage``, else ``$RLFORMULATE_OPTUNA_STORAGE``, else SQLite in the study's directory."""
    return cfg.search.storage or os.environ.get(STORAGE_ENV) or f"sqlite:///{Path(study_dir).resolve() / 'optuna.db'}"


def search_name(cfg: StudyConfig, keys: dict[str, str]) -> str:
    """The Optuna study's name: the study's name and a hash of its candidates' keys and search settings."""
    payload = {"keys": keys, "search": cfg.search.model_dump(exclude={"storage"}), "rungs": rung_steps(cfg)}
    return f"{cfg.name}-{hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:16]}"


def _pruner(cfg: StudyConfig):
    import optuna

    steps, rf = rung_steps(cfg), cfg.search.reduction_factor
    if cfg.search.strategy == "hyperband":
        return optuna.pruners.HyperbandPruner(min_resource=steps[0], max_resource=steps[-1], reduction_factor=rf)
    return optuna.pruners.SuccessiveHalvingPruner(min_resource=steps[0], reduction_factor=rf,
                                                  min_early_stopping_rate=0)


class SearchBook:
    """The Optuna study of one state-space search: who is alive at which rung, their scores, the budget."""

    def __init__(self, cfg: StudyConfig, study_dir: Path, keys: dict[str, str], storage: str | None = None):
        import optuna

        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.cfg, self.study_dir, self.keys = cfg, Path(study_dir), keys
        self.steps = rung_steps(cfg)
        self.names = [c.name for c in cfg.candidates]
        self.storage = storage or storage_url(cfg, study_dir)
        self.study = optuna.create_study(storage=self.storage, study_name=search_name(cfg, keys), direction="maximize",
                                         pruner=_pruner(cfg), load_if_exists=True)
        self._ids = self._trials()

    def _trials(self) -> dict[str, int]:
        """Candidate -> trial id; a candidate without a trial is enqueued and asked for now."""
        import optuna

        ids = {t.params["candidate"]: t._trial_id for t in self.study.get_trials(deepcopy=False)
               if "candidate" in t.params}
        for name in self.names:
            if name not in ids:
                self.study.enqueue_trial({"candidate": name}, skip_if_exists=True)
            while name not in ids:  # a trial enqueued by a killed execution comes first
                trial = self.study.ask()
                ids[trial.suggest_categorical("candidate", self.names)] = trial._trial_id
        self._trial_cls = optuna.trial.Trial
        return ids

    def _frozen(self, name: str):
        return self.study._storage.get_trial(self._ids[name])

    def trial(self, name: str):
        return self._trial_cls(self.study, self._ids[name])

    # what the storage says
    def reported(self, name: str, rung: int) -> bool:
        return self.steps[rung] in self._frozen(name).intermediate_values

    def state(self, name: str) -> str:
        return self._frozen(name).state.name  # RUNNING, PRUNED, COMPLETE

    def attrs(self, name: str) -> dict:
        return self._frozen(name).user_attrs

    def alive(self, rung: int) -> list[str]:
        """Candidates that enter ``rung``: at rung 0 all; after, those the pruner let through the rung before."""
        if rung == 0:
            return list(self.names)
        return [n for n in self.names if self.attrs(n).get(f"promoted_{rung - 1}")]

    def last_checkpoint(self, name: str, rung: int) -> str | None:
        """The policy saved after ``rung - 1`` (None at rung 0)."""
        return None if rung == 0 else self.attrs(name)[f"policy_dir_{rung - 1}"]

    def run_id(self, name: str) -> str | None:
        return self.attrs(name).get("mlflow_run_id")

    # what a finished rung task tells it
    def record(self, name: str, record: dict) -> None:
        """A candidate's finished rung: its score reported at its steps, its checkpoint, run and spend kept."""
        trial, rung = self.trial(name), record["rung"]
        spent = self.attrs(name)
        trial.set_user_attr(f"policy_dir_{rung}", record["policy_dir"])
        trial.set_user_attr("mlflow_run_id", record["mlflow_run_id"])
        trial.set_user_attr("cql_steps", spent.get("cql_steps", 0) + record["cql_steps"])
        trial.set_user_attr("fqe_steps", spent.get("fqe_steps", 0) + record["fqe_steps"])
        if "entry" in record:  # the last rung: the full assessment, kept for result.json
            entry = {**record["entry"], "mlflow_run_id": record["mlflow_run_id"]}
            write_atomic(contained(self.study_dir, "search", f"{name}.json"), json.dumps(entry))
        trial.report(record["score"], record["steps"])  # last: a reported rung is a finished rung

    def decide(self, rung: int) -> dict[str, str]:
        """The pruner's decision for every candidate that reported ``rung`` and has none yet: ``{name: decision}``.

        Decisions: ``promoted`` (trains on), ``pruned`` (told PRUNED) or ``complete`` (the last rung; told
        COMPLETE with its score). Taken in a seeded order; a decision already in the storage is kept.
        """
        from optuna.trial import TrialState

        order = np.random.default_rng([self.cfg.seed, rung]).permutation(len(self.names))
        out = {}
        for name in (self.names[i] for i in order):
            frozen = self._frozen(name)
            if frozen.state != TrialState.RUNNING or self.steps[rung] not in frozen.intermediate_values \
                    or frozen.user_attrs.get(f"promoted_{rung}"):
                continue
            trial = self.trial(name)
            if rung == len(self.steps) - 1:
                self.study.tell(trial, frozen.intermediate_values[self.steps[rung]])
                out[name] = "complete"
            elif trial.should_prune():
                trial.set_user_attr("pruned_at_rung", rung)
                self.study.tell(trial, state=TrialState.PRUNED)
                out[name] = "pruned"
            else:
                trial.set_user_attr(f"promoted_{rung}", True)
                out[name] = "promoted"
        return out

    # what result.json and MLflow get
    def rungs_of(self, name: str) -> list[dict]:
        """The candidate's rung scores: ``[{"rung", "steps", "score"}]``."""
        values = self._frozen(name).intermediate_values
        return [{"rung": k, "steps": s, "score": values[s]} for k, s in enumerate(self.steps) if s in values]

    def entry(self, name: str) -> dict | None:
        """The candidate's full entry after the last rung, or None."""
        path = self.study_dir / "search" / f"{name}.json"
        return json.loads(path.read_text()) if path.is_file() and self.state(name) == "COMPLETE" else None

    def budget(self) -> dict:
        """Steps spent (CQL and FQE, over every rung) against an exhaustive search's, which trains every
        candidate ``max_steps`` and fits FQE once at ``ope.fqe.n_steps``."""
        attrs = [self.attrs(n) for n in self.names]
        cql = sum(a.get("cql_steps", 0) for a in attrs)
        fqe = sum(a.get("fqe_steps", 0) for a in attrs)
        trained = sum(1 for c in self.cfg.candidates if c.policy != "random")
        ex_cql = trained * self.steps[-1]
        ex_fqe = len(self.names) * self.cfg.ope.fqe.n_steps * self.cfg.ope.fqe.ensemble
        return {"cql_steps": cql, "fqe_steps": fqe, "steps": cql + fqe,
                "exhaustive_cql_steps": ex_cql, "exhaustive_fqe_steps": ex_fqe, "exhaustive_steps": ex_cql + ex_fqe,
                "fraction": round((cql + fqe) / max(ex_cql + ex_fqe, 1), 4)}

    def summary(self) -> dict:
        """``result.json``'s ``search`` section."""
        return {"strategy": self.cfg.search.strategy, "reduction_factor": self.cfg.search.reduction_factor,
                "rungs": list(self.steps), "storage": _without_password(self.storage),
                "optuna_study": self.study.study_name, "budget": self.budget(),
                "candidates": {n: {"state": self.state(n).lower(), "rungs": self.rungs_of(n),
                                   **({"pruned_at_rung": self.attrs(n)["pruned_at_rung"]}
                                      if "pruned_at_rung" in self.attrs(n) else {})} for n in self.names}}


def _without_password(url: str) -> str:
    """A storage URL as result.json may show it: ``user:***@host``."""
    head, sep, tail = url.partition("@")
    if not sep or "://" not in head:
        return url
    scheme, _, cred = head.partition("://")
    return f"{scheme}://{cred.split(':')[0]}:***@{tail}" if ":" in cred else url


def close_decided(book: SearchBook, decisions: dict[str, str], tracking_uri: str) -> None:
    """End the child runs the pruner decided on: a pruned one tagged with its rung and steps, both FINISHED."""
    from rlformulate import tracking

    for name, decision in decisions.items():
        run_id = book.run_id(name)
        if decision == "promoted" or not run_id:
            continue
        if decision == "pruned":
            rung = book.attrs(name)["pruned_at_rung"]
            tracking.set_tags(tracking_uri, run_id, {PRUNED_TAG: rung, "rlformulate.pruned_at_steps": book.steps[rung]})
        tracking.end_run(tracking_uri, run_id, "FINISHED")


def log_budget(book: SearchBook, tracking_uri: str, parent_run_id: str) -> dict:
    """The parent run's record of the search: its settings as params, the steps spent against an exhaustive search's."""
    from rlformulate import tracking

    budget = book.budget()
    tracking.log_metrics(tracking_uri, parent_run_id, {f"search.{k}": float(v) for k, v in budget.items()})
    tracking.set_tags(tracking_uri, parent_run_id, {"rlformulate.search": book.cfg.search.strategy,
                                                    "rlformulate.optuna_study": book.study.study_name})
    return budget
