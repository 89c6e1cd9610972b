"""``rlformulate sweep CONFIG --seeds 0-9``: the study once per seed, under one MLflow sweep run.

Each seed is the study's own flow run (``run.run_flow``), with ``seed`` (and, with ``--vary-data``,
``dataset.collect.seed``) set to it, in ``<output-dir>/<study>-sweep/seed-<k>/``. The seeds share
the output directory's dataset cache, so a collect config that does not depend on the seed is
collected once; they share the tracking store, so every seed's parent run is in the study's
experiment, nested under the sweep run (``mlflow.parentRunId``, ``rlformulate.sweep.seed``).

``sweep.json`` is rewritten after every seed, so nothing finished is lost. Running the same sweep
again reuses the seeds that finished and reruns the others: a failed seed's study resumes under
its own parent run and retrains only its failed candidates, as ``rlformulate rerun`` does.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import torch

from rlformulate import tracking
from rlformulate.config.load import ConfigError
from rlformulate.files import contained, write_json_atomic
from rlformulate.flows.run import artifact_root, run_flow
from rlformulate.runs.execution import interrupt_session
from rlformulate.studies import load_config
from rlformulate.studies.state_space.sweep import (
    render_sweep,
    seed_entry,
    seed_overrides,
    summarize,
    varied_keys,
)
from rlformulate.tracking.runs import PARENT_RUN_TAG
from rlformulate.training.epochs import quiet_d3rlpy_logs

SWEEP_FILE = "sweep.json"


def _previous(sweep_dir: Path, identity: dict) -> tuple[str | None, dict[int, dict]]:
    """(sweep run id, entries by seed) of an earlier execution of the same sweep (config, overrides, varied keys)."""
    path = sweep_dir / SWEEP_FILE
    old = json.loads(path.read_text()) if path.is_file() else {}
    if not old or {k: old.get(k) for k in identity} != identity:
        return None, {}
    return old.get("sweep_run_id"), {e["seed"]: e for e in old.get("entries", [])}


def _shared_datasets(out: Path, seed_out: Path) -> None:
    """Every seed reads and writes the output directory's dataset cache (one collection when it is seed-free)."""
    (out / "datasets").mkdir(parents=True, exist_ok=True)
    link = seed_out / "datasets"
    if not link.exists():
        seed_out.mkdir(parents=True, exist_ok=True)
        link.symlink_to(out / "datasets", target_is_directory=True)


def _run_seed(cfg, seed: int, seed_out: Path, uri: str, sweep_run: str) -> dict:
    try:
        state = run_flow(cfg, seed_out, uri)
    except KeyboardInterrupt:
        interrupt_session(seed_out / cfg.name)
        raise
    if not state.is_completed():
        exc = state.result(raise_on_failure=False)
        if isinstance(exc, ConfigError):
            raise exc
        return {"seed": seed, "status": "failed", "error": f"{type(exc).__name__}: {exc}", "failed": []}
    entry = seed_entry(seed, state.result())
    tracking.set_tags(uri, entry["parent_run_id"], {PARENT_RUN_TAG: sweep_run, "rlformulate.sweep.seed": seed})
    return entry


def run_sweep(config: Path, overrides: list[str], seeds: list[int], vary_data: bool, out: Path, uri: str) -> int:
    """Run the sweep; print its table; returns 0 when every seed finished, 1 otherwise."""
    base = load_config(config, overrides)
    keys = varied_keys(base, vary_data)
    torch.set_num_threads(base.runtime.torch_threads)
    quiet_d3rlpy_logs()
    sweep_dir = contained(out, f"{base.name}-sweep")
    identity = {"study": base.name, "config": str(Path(config).resolve()), "overrides": list(overrides),
                "varies": keys}
    sweep_run, previous = _previous(sweep_dir, identity)
    exp = tracking.get_or_create_experiment(uri, base.name, artifact_root(uri, out))
    if sweep_run:
        tracking.reopen_run(uri, sweep_run)
    else:
        sweep_run = tracking.start_run(uri, exp, run_name=f"{base.name}/sweep",
                                       tags={"rlformulate.study": base.name, "rlformulate.kind": "sweep"})
        tracking.log_params(uri, sweep_run, {"sweep.seeds": ",".join(map(str, seeds)), "sweep.varies": ",".join(keys),
                                             "sweep.overrides": json.dumps(list(overrides))})
    entries: dict[int, dict] = {}

    def record() -> dict:
        listed = [entries[s] for s in seeds if s in entries]
        sweep = {**identity, "sweep_run_id": sweep_run, "tracking_uri": uri, "experiment_id": exp,
                 "entries": listed, "summary": summarize(listed)}
        write_json_atomic(sweep, sweep_dir / SWEEP_FILE)
        return sweep

    try:
        for seed in seeds:
            if previous.get(seed, {}).get("status") == "finished":
                entries[seed] = {**previous[seed], "reused": True}
                continue
            cfg = load_config(config, list(overrides) + seed_overrides(keys, seed))
            seed_out = sweep_dir / f"seed-{seed}"
            _shared_datasets(out, seed_out)
            print(f"rlformulate sweep: seed {seed} ({len(entries) + 1} of {len(seeds)})", file=sys.stderr, flush=True)
            entries[seed] = _run_seed(cfg, seed, seed_out, uri, sweep_run)
            record()
    except KeyboardInterrupt:
        record()
        tracking.end_run(uri, sweep_run, "KILLED")
        raise
    sweep = record()
    s = sweep["summary"]
    tracking.log_dict(uri, sweep_run, sweep, SWEEP_FILE)
    tracking.log_metrics(uri, sweep_run, {
        "sweep.finished": s["finished"], "sweep.within_noise": s["within_noise"], "sweep.matches": s["matches"],
        **({"sweep.regret_mean": s["regret"]["mean"], "sweep.regret_max": s["regret"]["max"]} if s["regret"] else {}),
        **({"sweep.spearman_mean": s["spearman"]["mean"]} if s["spearman"] else {}),
        **{f"sweep.picked.{k}": v for k, v in s["picked"].items()},
    })
    complete = s["finished"] == len(seeds)
    tracking.end_run(uri, sweep_run, "FINISHED" if complete else "FAILED")
    render_sweep(sweep)
    print(f"sweep: {sweep_dir / SWEEP_FILE}\nmlflow: {uri}  (rlformulate ui --output-dir {out})")
    return 0 if complete else 1
