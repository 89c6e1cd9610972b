"""The live progress stages, read from run.json and a real MLflow store (runs made by hand, exact stages)."""

import io

from rich.console import Console

from rlformulate import tracking
from rlformulate.flows.progress import _view, stages
from rlformulate.runs.record import update_record
from tests.flows.tiny import tiny_config


def test_stages_follow_the_child_runs(tmp_path):
    cfg = tiny_config("name=prog")  # 2 CQL epochs and 2 FQE epochs per candidate
    study = tmp_path / "prog"
    assert stages(cfg, study) == {"S_orig": "collecting", "S_more": "collecting", "S_less": "collecting"}

    uri = f"sqlite:///{tmp_path / 'mlflow.db'}"
    exp = tracking.get_or_create_experiment(uri, "prog")
    parent = tracking.start_run(uri, exp, "prog/run", {"rlformulate.kind": "state_space"})
    update_record(study, status="running", parent_run_id=parent, experiment_id=exp, tracking_uri=uri)
    child = lambda name: tracking.start_run(uri, exp, f"prog/{name}/0", {"rlformulate.candidate": name}, parent)  # noqa: E731
    orig, more = child("S_orig"), child("S_more")
    tracking.log_metrics(uri, orig, {"cql.loss": 1.0}, step=1)
    assert stages(cfg, study) == {"S_orig": "training 50%", "S_more": "training 0%", "S_less": "queued"}

    for epoch in (1, 2):
        tracking.log_metrics(uri, orig, {"cql.loss": 1.0}, step=epoch)
    tracking.log_metrics(uri, orig, {"fqe.loss": 0.5}, step=1)
    tracking.end_run(uri, more, "FAILED")
    less = child("S_less")
    tracking.set_tags(uri, less, {"rlformulate.reused_from": "x"})
    tracking.end_run(uri, less, "FINISHED")
    assert stages(cfg, study) == {"S_orig": "FQE 50%", "S_more": "failed", "S_less": "reused"}
    tracking.end_run(uri, orig, "FINISHED")
    current = stages(cfg, study)
    assert current["S_orig"] == "done"
    console = Console(record=True, width=100, file=io.StringIO())
    console.print(_view(cfg, current))
    drawn = console.export_text()
    assert "failed" in drawn and "reused" in drawn and "3/3" in drawn  # every candidate ended

    update_record(study, status="complete")  # a finished execution is not the one in progress
    assert set(stages(cfg, study).values()) == {"collecting"}
