"""The ``rlformulate`` command line (contract in DESIGN.md).

Exit codes: 0 every candidate finished; 1 at least one failed (partial results written);
2 the config or dataset was rejected before any training.

This module parses arguments and dispatches; the run path (Prefect, signals, KILLED runs) is
``rlformulate.flows.run``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from rlformulate.config.load import ConfigError
from rlformulate.flows.settings import configure_prefect, tracking_uri
from rlformulate.version import __version__

EXIT_OK, EXIT_FAILED, EXIT_REJECTED = 0, 1, 2
NO_REUSE_HELP = ("recompute every candidate: ignore results persisted by earlier runs and policies saved by them "
                 "(keys already change with the package's source; this forces it without a code change)")


DESCRIPTION = """\
Choose the state space and the reward of an RL problem from logged data: for each candidate,
train an offline agent (d3rlpy CQL), estimate its value by off-policy evaluation (FQE), and pick
the best. Runs are Prefect flows; results go to ./outputs/<study>/result.json and to MLflow."""

EPILOG = """\
examples:
  rlformulate run configs/lunarlander/state_space.quick.yaml      # the quick study (make demo)
  rlformulate validate configs/examples/own_logs.yaml             # check a config and its data
  rlformulate report outputs/lunarlander-state-space-quick        # the ranked table again
  rlformulate ui                                                  # browse the runs in MLflow

exit codes: 0 every candidate finished (a search's pruned candidates are in result.json's search section); 1 at least one failed (partial results written);
2 the config or dataset was rejected before any training.
"rlformulate COMMAND --help" says more about each command."""

#: command -> (one-line summary, what it does, an example)
COMMANDS = {
    "run": ("run the study a config declares",
            "Collect or load the dataset (a stored one with the same collect config is reused), run the\n"
            "study the config's `kind` declares, print the ranked table and write outputs/<study>/result.json.",
            "rlformulate run configs/lunarlander/state_space.quick.yaml --set train.n_steps=5000"),
    "rerun": ("retrain only the candidates that did not finish, under the same parent run",
              "Resume a study: reuse the finished candidates and compute only the missing or failed ones,\n"
              "attached to the same MLflow parent run.",
              "rlformulate rerun outputs/lunarlander-state-space-quick"),
    "validate": ("check a config and its dataset without training",
                 "Read the config and its dataset and check both (columns, rows, references); train nothing.",
                 "rlformulate validate configs/examples/own_logs.yaml"),
    "report": ("print a study's ranked table from its result.json or its MLflow parent run",
               "Print the ranked table again, from STUDY_DIR/result.json or from the tracking store alone\n"
               "(a parent run id); --html also writes a self-contained report.html.",
               "rlformulate report outputs/lunarlander-state-space-quick --html"),
    "serve": ("serve the study as a scheduled Prefect deployment (until Ctrl-C or SIGTERM)",
              "Create the deployment scheduled-study/<study name> and run its flow runs in this process, on the\n"
              "server in $PREFECT_API_URL (or a local one it starts). Unchanged data retrains nothing.",
              'rlformulate serve configs/lunarlander/state_space.yaml --cron "0 2 * * *"'),
    "sweep": ("run a state-space study once per seed; how often is its pick right?",
              "Run a state-space study once per seed and summarize how often its pick matched the ground\n"
              "truth's best, or was within noise of it (outputs/<study>-sweep/sweep.json).",
              "rlformulate sweep configs/lunarlander/state_space.quick.yaml --seeds 0-4"),
    "export": ("write a study's (or a stored dataset's) logged table with its schema",
               "Write the logged table a study read as dataset.parquet + schema.json, or as a local Minari dataset.",
               "rlformulate export outputs/own-logs --to parquet --output exports/own-logs"),
    "analyze": ("mean (sd) by agent x condition and Mann-Whitney U tests of a long-format table (an online "
                "study's table.csv, or real study logs)",
                "Summarize a long-format table (participant, agent, condition, metric, value) by agent x condition\n"
                "and test every pair of agents with two-sided Mann-Whitney U tests.",
                "rlformulate analyze outputs/matb-online-eval-quick/table.csv --out outputs/analysis"),
    "ui": ("start the MLflow UI on the study store (127.0.0.1)",
           "Start the MLflow UI on the study store, bound to 127.0.0.1, and print each study's experiment page\n"
           "and the compare view of its last execution's candidates.",
           "rlformulate ui --port 5000"),
}


def _command(sub, name: str) -> argparse.ArgumentParser:
    summary, description, example = COMMANDS[name]
    return sub.add_parser(name, help=summary, description=description, epilog=f"example:\n  {example}",
                          formatter_class=argparse.RawDescriptionHelpFormatter)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rlformulate", description=DESCRIPTION, epilog=EPILOG,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"rlformulate {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = _command(sub, "run")
    run.add_argument("config", type=Path, help="the study config (YAML)")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                     help="override a config value (repeatable), e.g. --set train.n_steps=5000")
    run.add_argument("--output-dir", type=Path, default=None, help="default: $RLFORMULATE_OUTPUT_DIR or ./outputs")
    run.add_argument("--tracking-uri", default=None, help="default: $MLFLOW_TRACKING_URI or sqlite:///<output-dir>/mlflow.db")
    run.add_argument("--no-reuse", action="store_true", help=NO_REUSE_HELP)

    rer = _command(sub, "rerun")
    rer.add_argument("target", help="a study directory (outputs/<study>) or an MLflow parent run id")
    rer.add_argument("--output-dir", type=Path, default=None)
    rer.add_argument("--tracking-uri", default=None)
    rer.add_argument("--no-reuse", action="store_true", help=NO_REUSE_HELP)

    val = _command(sub, "validate")
    val.add_argument("config", type=Path, help="the study config (YAML)")
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")

    rep = _command(sub, "report")
    rep.add_argument("target", help="a study directory (outputs/<study>), its result.json, or an MLflow parent run id")
    rep.add_argument("--html", action="store_true",
                     help="also write a self-contained report.html (tables, plots, config) and log it to MLflow")
    rep.add_argument("--output-dir", type=Path, default=None)
    rep.add_argument("--tracking-uri", default=None, help="for a parent run id: the store (default as for run)")

    srv = _command(sub, "serve")
    srv.add_argument("config", type=Path, help="the study config (YAML)")
    when = srv.add_mutually_exclusive_group()
    when.add_argument("--cron", default=None, help='a cron schedule, e.g. "0 2 * * *" (02:00 every night, UTC)')
    when.add_argument("--interval", type=float, default=None, metavar="SECONDS", help="run every SECONDS seconds")
    srv.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    srv.add_argument("--name", default=None, help="deployment name (default: the study's name)")
    srv.add_argument("--output-dir", type=Path, default=None)
    srv.add_argument("--tracking-uri", default=None,
                     help="default: $MLFLOW_TRACKING_URI or sqlite:///<output-dir>/mlflow.db")

    swp = _command(sub, "sweep")
    swp.add_argument("config", type=Path, help="the study config (YAML)")
    swp.add_argument("--seeds", required=True, help="seeds, e.g. 0-9 or 0,3,5-7")
    swp.add_argument("--vary-data", action="store_true",
                     help="also set dataset.collect.seed per seed (one dataset per seed; default: one shared dataset)")
    swp.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")
    swp.add_argument("--output-dir", type=Path, default=None)
    swp.add_argument("--tracking-uri", default=None, help="default: $MLFLOW_TRACKING_URI or sqlite:///<output-dir>/mlflow.db")

    exp = _command(sub, "export")
    exp.add_argument("target", help="a study directory (outputs/<study>), its result.json, or a stored table with "
                     "schema.json beside it (a collected dataset's directory)")
    exp.add_argument("--to", required=True, choices=["parquet", "minari"],
                     help="parquet: dataset.parquet + schema.json; minari: a local Minari dataset")
    exp.add_argument("--output", default=None, help="parquet: directory to write (default: ./exports/<dataset name>); "
                     "minari: the dataset id (default: rlformulate/<dataset name>-v0)")

    ana = _command(sub, "analyze")
    ana.add_argument("table", type=Path, help="CSV or Parquet with columns participant, agent, condition, metric, value")
    ana.add_argument("--out", type=Path, default=None, help="also write summary.csv, tests.csv and plots/<metric>.png")

    ui = _command(sub, "ui")
    ui.add_argument("--output-dir", type=Path, default=None)
    ui.add_argument("--tracking-uri", default=None)
    ui.add_argument("--port", type=int, default=5000)
    return p


def _output_dir(arg: Path | None) -> Path:
    return (arg or Path(os.environ.get("RLFORMULATE_OUTPUT_DIR", "outputs"))).resolve()


def _tracking_uri(arg: str | None, out: Path) -> str:
    return tracking_uri(out, arg)


def cmd_validate(args) -> int:
    from rlformulate.studies import load_config, validate

    cfg = load_config(args.config, args.overrides)
    summary = validate(cfg)
    print(f"{args.config}: ok. {summary}")
    return EXIT_OK


def cmd_run(args) -> int:
    from rlformulate.studies import load_config, validate

    cfg = load_config(args.config, args.overrides)
    validate(cfg)
    out = _output_dir(args.output_dir)
    _no_reuse(args)
    return _execute(cfg, out, _tracking_uri(args.tracking_uri, out))


def _no_reuse(args) -> None:
    """``--no-reuse``: before Prefect is imported, refresh its task cache; the library skips saved policies."""
    if args.no_reuse:
        os.environ["PREFECT_TASKS_REFRESH_CACHE"] = "true"
        os.environ["RLFORMULATE_NO_REUSE"] = "1"


def cmd_rerun(args) -> int:
    from rlformulate.runs.record import load_record
    from rlformulate.studies import parse_config

    out = _output_dir(args.output_dir)
    target = Path(args.target)
    record = load_record(target) if target.is_dir() else None
    if record:
        uri, parent, config = record["tracking_uri"], record["parent_run_id"], record["config"]
        out = target.resolve().parent
    else:
        uri = _tracking_uri(args.tracking_uri, out)
        parent, config = args.target, _config_of_run(uri, args.target)
    cfg = parse_config(config, f"config of {args.target}")
    _no_reuse(args)
    return _execute(cfg, out, uri, parent_run_id=parent)


def _config_of_run(uri: str, run_id: str) -> dict:
    from rlformulate import tracking

    try:
        return tracking.load_dict(uri, run_id, "config.json")
    except Exception as exc:  # noqa: BLE001 - any lookup failure means: not a study's parent run
        raise ConfigError(
            f"{run_id}: neither a study directory with run.json nor a parent run in {uri} ({type(exc).__name__})"
        ) from None


def _execute(cfg, out: Path, uri: str, parent_run_id: str | None = None) -> int:
    """Hand the study to the run path on the Prefect side, once Prefect's embedded defaults are set."""
    out.mkdir(parents=True, exist_ok=True)
    configure_prefect(out)
    from rlformulate.flows.run import execute

    return execute(cfg, out, uri, parent_run_id)


def cmd_serve(args) -> int:
    from rlformulate.studies import load_config, validate

    cfg = load_config(args.config, args.overrides)
    validate(cfg)
    if args.interval is not None and args.interval <= 0:
        raise ConfigError(f"--interval {args.interval:g}: must be a positive number of seconds")
    out = _output_dir(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    configure_prefect(out)
    from rlformulate.flows.serve import serve_study

    return serve_study(args.config, args.overrides, out, args.tracking_uri, args.name or cfg.name, args.cron,
                       args.interval)


def cmd_sweep(args) -> int:
    from rlformulate.studies import load_config, validate
    from rlformulate.studies.state_space.sweep import parse_seeds, varied_keys

    seeds = parse_seeds(args.seeds)
    cfg = load_config(args.config, args.overrides)
    varied_keys(cfg, args.vary_data)
    validate(cfg)
    out = _output_dir(args.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    configure_prefect(out)
    from rlformulate.flows.sweep import run_sweep

    return run_sweep(args.config, args.overrides, seeds, args.vary_data, out, _tracking_uri(args.tracking_uri, out))


def cmd_report(args) -> int:
    import tempfile

    from rlformulate import tracking
    from rlformulate.studies import render
    from rlformulate.studies.html_report import write_html_report

    target = Path(args.target)
    if target.exists():
        path = target / "result.json" if target.is_dir() else target
        if not path.is_file():
            raise ConfigError(f"{path}: no result.json here; run the study first")
        result = json.loads(path.read_text())
        render(result)
        if args.html:
            print(f"report: {write_html_report(result, path.parent, path.parent / 'report.html')}")
        return EXIT_OK
    if "/" in args.target or args.target.endswith(".json"):
        raise ConfigError(f"{target}: no result.json here; run the study first")
    uri = _tracking_uri(args.tracking_uri, _output_dir(args.output_dir))
    try:  # a parent run id: the table from the tracking store alone
        result = tracking.load_dict(uri, args.target, "result.json")
    except Exception as exc:  # noqa: BLE001 - any lookup failure means: not a finished study's parent run
        raise ConfigError(f"{args.target}: neither a study directory nor a parent run with result.json in {uri} "
                          f"({type(exc).__name__})") from None
    render(result)
    if args.html:
        with tempfile.TemporaryDirectory() as tmp:
            tracking.download_artifacts(uri, args.target, Path(tmp))
            out = Path.cwd() / f"{result['study']}-report.html"
            print(f"report: {write_html_report(result, Path(tmp), out)}")
    return EXIT_OK


def _ui_urls(uri: str, ui: str) -> list[str]:
    """The experiment page (shared view) and the compare view of the last execution's candidates, per study."""
    from rlformulate import tracking

    return [line for exp in tracking.study_experiments(uri) for line in (
        f"{exp['name']}: {tracking.experiment_url(ui, exp['experiment_id'])}",
        *([f"  compare its last run's candidates: {tracking.compare_url(ui, exp['experiment_id'], exp['children'])}"]
          if exp["children"] else []))]


def cmd_export(args) -> int:
    from rlformulate.data.export import (
        dataset_to_export,
        export_minari,
        export_parquet,
        reward_weights,
    )

    data = dataset_to_export(args.target)  # ConfigError before anything is written
    if args.to == "minari":
        weights = reward_weights(args.target, data)
        dataset_id = export_minari(data, args.output or f"rlformulate/{data.name}-v0", weights)
        print(f"{args.target}: {data.n_transitions} transitions in {data.n_episodes} episodes -> Minari dataset "
              f"{dataset_id} (reward {weights}; load it with minari.load_dataset({dataset_id!r}))")
        return EXIT_OK
    path = export_parquet(data, (Path(args.output) if args.output else Path("exports") / data.name).resolve())
    print(f"{args.target}: {data.n_transitions} transitions in {data.n_episodes} episodes -> {path} and "
          f"{path.with_name('schema.json')} (fingerprint {data.fingerprint})")
    return EXIT_OK


def cmd_analyze(args) -> int:
    from rlformulate.studies.online_eval.report import analyze_file

    analyze_file(args.table, args.out)
    return EXIT_OK


def cmd_ui(args) -> int:
    out = _output_dir(args.output_dir)
    uri = _tracking_uri(args.tracking_uri, out)
    ui = f"http://127.0.0.1:{args.port}"
    try:
        urls = _ui_urls(uri, ui)
    except Exception as exc:  # noqa: BLE001 - the links are a convenience; the UI starts regardless
        urls = [f"(no study links: {type(exc).__name__}: {exc})"]
    print(f"rlformulate: MLflow UI on {ui} (store {uri})", *urls, sep="\n", flush=True)
    # one user browsing runs: one worker, and none of MLflow 3's job execution (GenAI jobs; a job runner and eight
    # huey consumers), so the UI answers in seconds rather than after starting a dozen processes
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri, "--host", "127.0.0.1",
           "--port", str(args.port), "--workers", "1"]
    if uri.startswith("sqlite:"):
        cmd += ["--default-artifact-root", (out / "mlartifacts").as_uri()]
    os.environ.setdefault("MLFLOW_SERVER_ENABLE_JOB_EXECUTION", "false")
    os.execv(sys.executable, cmd)
    return EXIT_OK  # not reached


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handler = {"run": cmd_run, "rerun": cmd_rerun, "validate": cmd_validate, "report": cmd_report, "serve": cmd_serve,
               "sweep": cmd_sweep, "export": cmd_export, "analyze": cmd_analyze, "ui": cmd_ui}[args.command]
    try:
        return handler(args)
    except ConfigError as exc:
        print(f"rlformulate: {exc}", file=sys.stderr)
        return EXIT_REJECTED
    except KeyboardInterrupt:
        print("rlformulate: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
