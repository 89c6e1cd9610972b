"""A self-contained HTML report of a study: its table, its plots (embedded PNGs) and its config.

``rlformulate report STUDY_DIR --html`` writes ``report.html`` beside ``result.json`` and logs it
to the study's MLflow parent run. One file, no external resources: it can be mailed or archived.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path

import yaml

from rlformulate import tracking
from rlformulate.files import write_atomic
from rlformulate.runs.fan_in import recorded
from rlformulate.studies.registry import get

_STYLE = """body{font-family:system-ui,sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.5em}h2{font-size:1.15em;margin-top:2em;border-bottom:1px solid #ddd}
figure{display:inline-block;margin:0 1em 1em 0}figcaption{font-size:.85em;color:#555}
img{max-width:100%;border:1px solid #eee}pre.config{background:#f7f7f7;padding:1em;overflow:auto;font-size:.85em}
dl{display:grid;grid-template-columns:max-content auto;gap:.2em 1em}dt{font-weight:600}"""


def _table_html(result: dict) -> str:
    return recorded(get(result["kind"]).render, result).export_html(inline_styles=True, code_format="<pre class=\"table\">{code}</pre>")


def _figure(png: Path, root: Path) -> str:
    data = base64.b64encode(png.read_bytes()).decode()
    label = html.escape(str(png.relative_to(root)))
    return f'<figure><img alt="{label}" src="data:image/png;base64,{data}"><figcaption>{label}</figcaption></figure>'


def p_best_of(result: dict) -> dict[str, float]:
    """``{candidate: P(best)}`` in the ranking's order, for the candidates whose selection estimate has one."""
    est = result.get("selection_rule", "argmax:fqe").split(":", 1)[-1]
    by = {e["name"]: ((e.get("ope") or {}).get(est) or {}).get("p_best") for e in result["candidates"]}
    order = list(result.get("ranking") or []) + [n for n in by if n not in (result.get("ranking") or [])]
    return {n: by[n] for n in order if by.get(n) is not None}


def html_report(result: dict, plots_dir: Path) -> str:
    """The report of ``result``, with every PNG under ``plots_dir`` (the study directory) embedded."""
    mlflow = result.get("mlflow") or {}
    facts = {
        "study": result["study"], "kind": result["kind"], "selection rule": result["selection_rule"],
        "selected": result.get("selected"), "ranking": ", ".join(result.get("ranking") or []),
        "dataset": f"{result['dataset']['path']} ({result['dataset']['n_episodes']} episodes, "
                   f"{result['dataset']['n_transitions']} transitions, {result['dataset']['fingerprint']})",
        "MLflow": f"{mlflow.get('tracking_uri')} (experiment {mlflow.get('experiment_id')}, parent run "
                  f"{mlflow.get('parent_run_id')})",
        "Prefect": ", ".join(f"{k} {v}" for k, v in (result.get("prefect") or {}).items() if v),
    }
    if result.get("search"):
        from rlformulate.studies.state_space.report import search_budget_text

        facts["search"] = f"{result['search']['strategy']}, rungs at {result['search']['rungs']} CQL steps; " \
                          + search_budget_text(result["search"])
    chances = p_best_of(result)
    if chances:
        replicates = result.get("p_best_replicates")
        facts["P(best)"] = ", ".join(f"{n} {p:.2f}" for n, p in chances.items()) + (
            f" ({replicates} paired bootstrap replicates)" if replicates else "")
    pngs = sorted(p for p in plots_dir.rglob("*.png") if "policies" not in p.relative_to(plots_dir).parts)
    body = [f"<h1>{html.escape(result['study'])}</h1>",
            "<dl>" + "".join(f"<dt>{html.escape(k)}</dt><dd>{html.escape(str(v))}</dd>" for k, v in facts.items()) + "</dl>",
            "<h2>Results</h2>", _table_html(result),
            "<h2>Plots</h2>", "".join(_figure(p, plots_dir) for p in pngs) or "<p>No plots.</p>",
            "<h2>Config</h2>",
            f'<pre class="config">{html.escape(yaml.safe_dump(result.get("config", {}), sort_keys=False))}</pre>']
    return (f"<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{html.escape(result['study'])}: "
            f"rlformulate report</title><style>{_STYLE}</style></head><body>{''.join(body)}</body></html>\n")


def write_html_report(result: dict, plots_dir: Path, path: Path, log: bool = True) -> Path:
    """Write the report to ``path``; with ``log``, also as an artifact of the study's MLflow parent run."""
    write_atomic(path, html_report(result, plots_dir))
    mlflow = result.get("mlflow") or {}
    if log and mlflow.get("parent_run_id"):
        tracking.log_artifact(mlflow["tracking_uri"], mlflow["parent_run_id"], str(path))
    return path
