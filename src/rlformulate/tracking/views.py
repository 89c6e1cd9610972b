"""What the MLflow UI opens on: a shared view of a study's experiment, and the URLs that show it.

MLflow's UI reads a shared view from the experiment tag ``mlflow.sharedViewState.<key>`` (its
"Share" button writes the same tag) when the page URL carries ``?viewStateShareKey=<key>``: the
runs table's search filter, sort order and columns. ``share_view`` writes one that lists the
last execution's candidates, sorted by the selection metric, with the OPE and ground-truth
columns shown; ``experiment_url`` and ``compare_url`` are what ``rlformulate ui`` prints.
"""

from __future__ import annotations

import json
from urllib.parse import quote

from rlformulate.tracking.runs import PARENT_RUN_TAG, _client

VIEW_KEY = "rlformulate"
SHARED_VIEW_TAG = f"mlflow.sharedViewState.{VIEW_KEY}"


def share_view(tracking_uri: str, experiment_id: str, parent_run_id: str, metrics: list[str], order_by: str,
               tags: tuple[str, ...] = ("rlformulate.candidate", "rlformulate.selected")) -> dict:
    """Write the experiment's shared view: the children of ``parent_run_id``, best ``order_by`` first."""
    state = {
        "searchFilter": f"tags.`{PARENT_RUN_TAG}` = '{parent_run_id}'",
        "orderByKey": f"metrics.`{order_by}`",
        "orderByAsc": False,
        "selectedColumns": [f"tags.`{t}`" for t in tags] + [f"metrics.`{m}`" for m in metrics]
        + ["attributes.`Dataset`"],
    }
    _client(tracking_uri).set_experiment_tag(experiment_id, SHARED_VIEW_TAG, json.dumps(state))
    return state


def experiment_url(ui: str, experiment_id: str) -> str:
    """The experiment's runs, in the shared view (``ui``: the UI's base URL, e.g. http://127.0.0.1:5000)."""
    return f"{ui.rstrip('/')}/#/experiments/{experiment_id}/runs?viewStateShareKey={VIEW_KEY}"


def compare_url(ui: str, experiment_id: str, run_ids: list[str]) -> str:
    """MLflow's compare view of ``run_ids`` (params, metrics and charts side by side)."""
    runs, experiments = quote(json.dumps(run_ids, separators=(",", ":"))), quote(json.dumps([experiment_id]))
    return f"{ui.rstrip('/')}/#/compare-runs?runs={runs}&experiments={experiments}"


def study_experiments(tracking_uri: str) -> list[dict]:
    """The studies in a store: ``{name, experiment_id, parent_run_id, children}`` of each one's last execution."""
    client, out = _client(tracking_uri), []
    for exp in client.search_experiments():
        parents = client.search_runs([exp.experiment_id], "tags.`rlformulate.kind` LIKE '%'",
                                     order_by=["attributes.start_time DESC"], max_results=1)
        if not parents:
            continue
        parent = parents[0].info.run_id
        children = client.search_runs([exp.experiment_id], f"tags.`{PARENT_RUN_TAG}` = '{parent}'",
                                      order_by=["attributes.start_time ASC"])
        out.append({"name": exp.name, "experiment_id": exp.experiment_id, "parent_run_id": parent,
                    "children": [r.info.run_id for r in children]})
    return out
