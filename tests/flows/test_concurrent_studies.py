"""Issue 18, item 4: studies started at once against one output directory and one SQLite store.

Three ``rlformulate run`` processes at once, on tiny budgets: two different studies and a second
execution of one of them. Every candidate trains in a worker process (the process runner), so
several processes write per-epoch metrics to the one store. All of them finish, every run is
recorded, nobody is shown "database is locked", and the two executions of the same study keep
their own records (``executions/<parent run id>/``) while ``run.json`` points at the latest.
"""

import json
import subprocess
import sys

import pytest
from mlflow import MlflowClient

from tests.flows.tiny import QUICK, TINY

pytestmark = pytest.mark.slow


def _start(tmp_path, out, name):
    sets = [a for s in TINY + [f"name={name}", "runtime.max_workers=2"] for a in ("--set", s)]
    return subprocess.Popen([sys.executable, "-m", "rlformulate.cli", "run", str(QUICK), *sets, "--output-dir", str(out)],
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_studies_at_once_share_one_output_dir_and_store(tmp_path, shared_api):
    out = tmp_path / "outputs"
    procs = {"a": _start(tmp_path, out, "tiny-a"), "b": _start(tmp_path, out, "tiny-b"),
             "a2": _start(tmp_path, out, "tiny-a")}
    logs = {k: p.communicate(timeout=900)[0] for k, p in procs.items()}
    for k, p in procs.items():
        assert p.returncode == 0, f"{k}:\n{logs[k][-4000:]}"
        assert "database is locked" not in logs[k].lower(), logs[k][-4000:]

    client = MlflowClient(tracking_uri=f"sqlite:///{out / 'mlflow.db'}")
    parents = {}
    for study, executions in (("tiny-a", 2), ("tiny-b", 1)):
        exp = client.get_experiment_by_name(study)
        runs = client.search_runs([exp.experiment_id])
        tops = [r for r in runs if "mlflow.parentRunId" not in r.data.tags]
        assert len(tops) == executions and all(r.info.status == "FINISHED" for r in tops)
        parents[study] = {r.info.run_id for r in tops}
        for top in tops:
            record = json.loads((out / study / "executions" / top.info.run_id / "run.json").read_text())
            result = json.loads((out / study / "executions" / top.info.run_id / "result.json").read_text())
            assert record["parent_run_id"] == top.info.run_id == result["mlflow"]["parent_run_id"]
            assert record["status"] == "complete"
            assert [c["status"] for c in result["candidates"]] == ["finished"] * 3
            children = [r for r in runs if r.data.tags.get("mlflow.parentRunId") == top.info.run_id
                        and r.info.status == "FINISHED"]
            assert sorted(r.data.tags["rlformulate.candidate"] for r in children) == ["S_less", "S_more", "S_orig"]
            assert {c["mlflow_run_id"] for c in result["candidates"]} == {r.info.run_id for r in children}
            for child in children:  # per-epoch metrics of every worker reached the store (2 epochs of CQL and FQE)
                losses = [k for k in child.data.metrics if k.endswith("loss")]
                assert losses, child.data.metrics
                assert all(len(client.get_metric_history(child.info.run_id, k)) == 2 for k in losses)

        latest = json.loads((out / study / "run.json").read_text())
        assert latest["execution"] == f"executions/{latest['parent_run_id']}"
        assert latest["parent_run_id"] in parents[study]
        assert json.loads((out / study / "result.json").read_text()) == \
            json.loads((out / study / latest["execution"] / "result.json").read_text())
