"""The ``rlformulate`` command line (contract in DESIGN.md).

Exit codes: 0 every candidate finished; 1 at least one failed (partial results written);
2 the config or dataset was rejected before any training.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from pathlib import Path

from rlformulate.config.load import ConfigError

EXIT_OK, EXIT_FAILED, EXIT_REJECTED = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rlformulate", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run the study a config declares")
    run.add_argument("config", type=Path)
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                     help="override a config value (repeatable), e.g. --set train.n_steps=5000")
    run.add_argument("--output-dir", type=Path, default=None, help="default: $RLFORMULATE_OUTPUT_DIR or ./outputs")
    run.add_argument("--tracking-uri", default=None, help="default: $MLFLOW_TRACKING_URI or sqlite:///<output-dir>/mlflow.db")

    rer = sub.add_parser("rerun", help="retrain only the candidates that did not finish, under the same parent run")
    rer.add_argument("target", help="a study directory (outputs/<study>) or an MLflow parent run id")
    rer.add_argument("--output-dir", type=Path, default=None)
    rer.add_argument("--tracking-uri", default=None)

    val = sub.add_parser("validate", help="check a config and its dataset without training")
    val.add_argument("config", type=Path)
    val.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE")

    rep = sub.add_parser("report", help="print a study's ranked table from its result.json")
    rep.add_argument("study_dir", type=Path)

    ui = sub.add_parser("ui", help="start the MLflow UI on the study store (127.0.0.1)")
    ui.add_argument("--output-dir", type=Path, default=None)
    ui.add_argument("--tracking-uri", default=None)
    ui.add_argument("--port", type=int, default=5000)
    return p


def _output_dir(arg: Path | None) -> Path:
    return (arg or Path(os.environ.get("RLFORMULATE_OUTPUT_DIR", "outputs"))).resolve()


def _tracking_uri(arg: str | None, out: Path) -> str:
    return arg or os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{out / 'mlflow.db'}"


def _artifact_root(uri: str, out: Path) -> str | None:
    """Local stores keep artifacts in <output-dir>/mlartifacts; a server decides for itself."""
    return (out / "mlartifacts").as_uri() if uri.startswith("sqlite:") else None


def _configure_prefect(out: Path) -> None:
    """Embedded defaults, read once at the edge, before Prefect is imported."""
    os.environ.setdefault("PREFECT_HOME", str(out / ".prefect"))
    os.environ.setdefault("PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS", "120")
    os.environ.setdefault("PREFECT_RESULTS_PERSIST_BY_DEFAULT", "false")
    os.environ.setdefault("PREFECT_LOGGING_EXTRA_LOGGERS", "rlformulate")
    os.environ.setdefault("PREFECT_SERVER_ANALYTICS_ENABLED", "false")
    os.environ.setdefault("MLFLOW_ENABLE_ARTIFACTS_PROGRESS_BAR", "false")


def cmd_validate(args) -> int:
    from rlformulate.config import load_config
    from rlformulate.config.kinds import validator

    cfg = load_config(args.config, args.overrides)
    summary = validator(cfg.kind)(cfg)
    print(f"{args.config}: ok. {summary}")
    return EXIT_OK


def cmd_run(args) -> int:
    from rlformulate.config import load_config
    from rlformulate.config.kinds import validator

    cfg = load_config(args.config, args.overrides)
    validator(cfg.kind)(cfg)
    out = _output_dir(args.output_dir)
    return _execute(cfg, out, _tracking_uri(args.tracking_uri, out))


def cmd_rerun(args) -> int:
    from rlformulate.config.load import parse_config
    from rlformulate.session import load_record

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
    out.mkdir(parents=True, exist_ok=True)
    _configure_prefect(out)

    import torch

    torch.set_num_threads(cfg.runtime.torch_threads)
    from rlformulate.train import quiet_d3rlpy_logs

    quiet_d3rlpy_logs()
    from prefect.exceptions import TerminationSignal

    from flows import runner
    from flows.runtime import local_api, stop_workers
    from rlformulate.report import render
    from rlformulate.session import interrupt_session

    def stop(signum, frame=None):  # Ctrl-C or SIGTERM: mark the runs KILLED, stop the workers, exit 128 + signum
        name = signal.Signals(signum).name
        print(f"\nrlformulate: {name}; marking the study's runs KILLED", file=sys.stderr)
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            interrupt_session(out / cfg.name)
        finally:
            stop_workers()
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(128 + signum)

    signal.signal(signal.SIGINT, stop)
    signal.signal(signal.SIGTERM, stop)  # outside the flow; inside it, Prefect's bridge raises TerminationSignal
    with local_api(needed=cfg.runtime.task_runner == "process"):
        try:
            state = runner(cfg.kind)(cfg, out, uri, _artifact_root(uri, out), parent_run_id)
        except TerminationSignal as exc:  # SIGTERM inside the flow; PromptProcessPool has stopped the workers
            stop(exc.signal)
    if not state.is_completed():
        exc = state.result(raise_on_failure=False)
        if isinstance(exc, ConfigError):
            raise exc
        print(f"rlformulate: the study failed: {exc}", file=sys.stderr)
        return EXIT_FAILED
    result = state.result()
    render(result)
    print(f"result: {out / cfg.name / 'result.json'}\nmlflow: {uri}  (rlformulate ui --output-dir {out})")
    return EXIT_OK if all(e["status"] == "finished" for e in result["candidates"]) else EXIT_FAILED


def cmd_report(args) -> int:
    from rlformulate.report import render

    path = args.study_dir / "result.json" if args.study_dir.is_dir() else args.study_dir
    if not path.is_file():
        raise ConfigError(f"{path}: no result.json here; run the study first")
    render(json.loads(path.read_text()))
    return EXIT_OK


def cmd_ui(args) -> int:
    out = _output_dir(args.output_dir)
    uri = _tracking_uri(args.tracking_uri, out)
    cmd = [sys.executable, "-m", "mlflow", "ui", "--backend-store-uri", uri, "--host", "127.0.0.1",
           "--port", str(args.port)]
    if uri.startswith("sqlite:"):
        cmd += ["--default-artifact-root", (out / "mlartifacts").as_uri()]
    os.execv(sys.executable, cmd)
    return EXIT_OK  # not reached


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    handler = {"run": cmd_run, "rerun": cmd_rerun, "validate": cmd_validate, "report": cmd_report, "ui": cmd_ui}[args.command]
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
