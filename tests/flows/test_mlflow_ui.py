"""What a user sees in MLflow: the conventions the UI reads, the pick recoverable from MLflow alone, the
HTML report, and the UI itself in headless Chromium (Debian's chromium and chromium-driver, via selenium)."""

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mlflow import MlflowClient

from rlformulate.evaluation.selection import rank
from rlformulate.flows.state_space import run_state_space_study
from tests.components import chromium
from tests.flows.stack import ROOT, free_port, service, wait_http
from tests.flows.tiny import tiny_config

pytestmark = pytest.mark.slow
SCREENSHOTS = "test-screenshots"  # under the repository's outputs/ (git-ignored), kept after the run


@pytest.fixture(scope="module")
def study(tmp_path_factory, prefect_api):
    out = tmp_path_factory.mktemp("ui-study") / "outputs"
    out.mkdir()
    uri = f"sqlite:///{out / 'mlflow.db'}"
    cfg = tiny_config("name=ui-tiny", "runtime.task_runner=thread")
    result = run_state_space_study(cfg, out, uri, (out / "mlartifacts").as_uri()).result()
    return out, uri, result


def test_mlflow_records_follow_the_ui_conventions_and_give_the_pick(study):
    out, uri, result = study
    client = MlflowClient(uri)
    exp_id, parent_id = result["mlflow"]["experiment_id"], result["mlflow"]["parent_run_id"]
    exp = client.get_experiment(exp_id)
    assert exp.tags["mlflow.experimentKind"] == "custom_model_development"  # the UI opens on training runs
    view = json.loads(exp.tags["mlflow.sharedViewState.rlformulate"])
    assert view["searchFilter"] == f"tags.`mlflow.parentRunId` = '{parent_id}'"
    assert view["orderByKey"] == "metrics.`ope.fqe.value`" and "metrics.`gt.discounted_mean`" in view["selectedColumns"]

    # the tie-aware verdict and the FQE convergence check (2 FQE epochs: too few to tell)
    v = result["verdict"]
    assert v["best"] == result["ground_truth_selected"] and v["verdict"] in (
        "matches", "within noise of the best", "does not match")
    assert (v["verdict"] == "matches") == result["selection_matches_ground_truth"]
    assert result["ope_ties"][0] == result["selected"]
    for c in result["candidates"]:
        assert c["fqe_convergence"] == {"converged": None, "drift": None, "window": 3, "tolerance": 0.05, "epochs": 2}
        assert c["ground_truth"]["discounted_se"] == pytest.approx(c["ground_truth"]["discounted_std"] / 3 ** 0.5)

    parent = client.get_run(parent_id)
    note = parent.data.tags["mlflow.note.content"]
    assert f"selected: {result['selected']}" in note and "ground-truth best" in note and "S_less" in note
    assert {a.path for a in client.list_artifacts(parent_id)} >= {
        "result.json", "ranking.json", "ope_vs_ground_truth.png", "training_curves.png", "state_utilization.png"}
    digest = result["dataset"]["fingerprint"].removeprefix("sha256:")[:36]
    assert [d.dataset.digest for d in parent.inputs.dataset_inputs] == [digest]

    # "MLflow tracks OPE scores and picks the argmax": the pick from MLflow alone, as result.json has it
    children = client.search_runs([exp_id], f"tags.`mlflow.parentRunId` = '{parent_id}' and "
                                  "attributes.status = 'FINISHED'", order_by=["metrics.`ope.fqe.value` DESC"])
    assert children[0].data.tags["rlformulate.candidate"] == result["selected"]
    by_lower = client.search_runs([exp_id], f"tags.`mlflow.parentRunId` = '{parent_id}'",
                                  order_by=["metrics.`ope.fqe.ci_low` DESC"])
    assert by_lower[0].data.tags["rlformulate.candidate"] == rank(result["candidates"], "fqe", "lower_bound")[0]
    for run in children:
        name = run.data.tags["rlformulate.candidate"]
        assert run.info.run_name == f"ui-tiny/{name}/0"
        assert run.data.tags["rlformulate.selected"] == str(name == result["selected"]).lower()
        assert {"ope.fqe.value", "ope.fqe.ci_low", "ope.fqe.ci_high", "gt.discounted_mean", "gt.return_mean"} <= set(
            run.data.metrics)
        assert not [m for m in run.data.metrics if ".time_" in m]  # d3rlpy's timings are off by default
        assert len(client.get_metric_history(run.info.run_id, "cql.loss")) == 2  # one point per epoch
        assert [d.dataset.digest for d in run.inputs.dataset_inputs] == [digest]


def _cli(*args, cwd):
    return subprocess.run([sys.executable, "-m", "rlformulate.cli", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_report_from_the_tracking_store_alone_and_the_html_report(study, tmp_path):
    out, uri, result = study
    elsewhere = _cli("report", result["mlflow"]["parent_run_id"], "--tracking-uri", uri, cwd=tmp_path)
    assert elsewhere.returncode == 0, elsewhere.stderr[-2000:]
    assert f"selected: {result['selected']}" in elsewhere.stdout and "S_orig" in elsewhere.stdout

    html = _cli("report", str(out / "ui-tiny"), "--html", cwd=tmp_path)
    assert html.returncode == 0, html.stderr[-2000:]
    page = (out / "ui-tiny/report.html").read_text()
    assert page.count('src="data:image/png;base64,') >= 3  # estimates, training curves, state utilization
    assert "ope_vs_ground_truth.png" in page and "ui-tiny" in page and "n_steps_per_epoch" in page
    assert "http://" not in page.replace("http://www.w3.org", "")  # self-contained
    assert "report.html" in {a.path for a in MlflowClient(uri).list_artifacts(result["mlflow"]["parent_run_id"])}
    unknown = _cli("report", "nowhere/at-all", cwd=tmp_path)
    assert unknown.returncode == 2 and "no result.json here" in unknown.stderr


def test_the_mlflow_ui_in_headless_chromium(study, tmp_path):
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    browser, driver = chromium()  # skips, or fails under CI=true, naming Chromium when it is missing
    out, uri, result = study
    shots = Path(os.environ.get("RLFORMULATE_SCREENSHOTS", ROOT / "outputs" / SCREENSHOTS))
    shots.mkdir(parents=True, exist_ok=True)
    port = free_port()
    log = tmp_path / "ui.log"
    cmd = ["rlformulate", "ui", "--output-dir", str(out), "--port", str(port)]
    with service(cmd, {}, log) as ui:
        wait_http(f"http://127.0.0.1:{port}/health", ui, log)
        printed = log.read_text()
        exp_url = re.search(r"ui-tiny: (http://\S+)", printed).group(1)
        compare = re.search(r"compare its last run's candidates: (http://\S+)", printed).group(1)
        options = webdriver.ChromeOptions()
        options.binary_location = browser
        for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                     "--disable-background-networking", "--disable-component-update", "--disable-sync",
                     "--no-first-run", "--window-size=2400,1000", f"--user-data-dir={tmp_path / 'chrome'}"):
            options.add_argument(flag)
        chrome = webdriver.Chrome(service=Service(driver), options=options)
        page = "experiment_runs"
        try:
            text = lambda: chrome.find_element("tag name", "body").text  # noqa: E731
            ope_header = lambda _: next(iter(  # noqa: E731
                e for e in chrome.find_elements("xpath", "//*[normalize-space(text())='ope.fqe.value']")
                if e.is_displayed() and e.rect["x"] > 0), None)
            for attempt in range(3):  # MLflow's UI applies a shared view's columns after the runs load, not always
                chrome.get(exp_url)
                WebDriverWait(chrome, 90).until(
                    lambda _: all(f"ui-tiny/{n}/0" in text() for n in ("S_orig", "S_more", "S_less")))
                try:
                    header = WebDriverWait(chrome, 20).until(ope_header)
                    break
                except TimeoutException:
                    if attempt == 2:
                        raise
            time.sleep(1)
            chrome.save_screenshot(str(shots / "experiment_runs.png"))
            width = chrome.execute_script("return window.innerWidth")
            assert header.rect["x"] + header.rect["width"] <= width  # the OPE column is on screen
            page = text()
            assert "Send your first trace" not in page  # not the GenAI mode
            assert "Sort: ope.fqe.value" in page and "gt.discounted_mean" in page
            page = "compare_candidates"
            chrome.get(compare)
            WebDriverWait(chrome, 90).until(lambda _: "Comparing 3 Runs" in text() and "ui-tiny/S_orig/0" in text())
            WebDriverWait(chrome, 30).until(lambda _: "cql.loss" in text())
            time.sleep(1)
            chrome.save_screenshot(str(shots / "compare_candidates.png"))
            assert "time_sample_batch" not in text()
        except Exception:
            chrome.save_screenshot(str(shots / f"{page}-failed.png"))  # what the browser showed
            (shots / f"{page}-failed.txt").write_text(chrome.find_element("tag name", "body").text)
            raise
        finally:
            chrome.quit()
    assert (shots / "experiment_runs.png").stat().st_size > 10_000
    print(f"screenshots: {shots}")
