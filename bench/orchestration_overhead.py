"""Orchestration overhead (Prefect + MLflow) as a share of a study's wall time.

Runs the same study twice on the same, already collected dataset:
1. the library directly: ``score_candidate`` for each candidate in turn, no Prefect, no MLflow;
2. the command line, ``rlformulate run`` (Prefect flow, local API, MLflow SQLite store, champion
   registration), with ``runtime.max_workers=1`` so both do the same work serially.
The difference is the orchestration overhead. It also times the CLI with the configured
parallelism. Prints a table, then one JSON line.

    python bench/orchestration_overhead.py [--config configs/lunarlander/state_space.quick.yaml]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def cli_run(config: Path, out: Path, *sets: str) -> float:
    args = [sys.executable, "-m", "rlformulate.cli", "run", str(config), "--output-dir", str(out)]
    for s in sets:
        args += ["--set", s]
    t = time.perf_counter()
    proc = subprocess.run(args, cwd=out.parent, capture_output=True, text=True)
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(f"rlformulate run failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return wall


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "configs/lunarlander/state_space.quick.yaml")
    args = p.parse_args()

    import torch

    from rlformulate import load_config
    from rlformulate.data import sources
    from rlformulate.studies.state_space import score_candidate
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    quiet_d3rlpy_logs()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "outputs"
        cfg = load_config(args.config, ["runtime.show_progress=false"])
        torch.set_num_threads(cfg.runtime.torch_threads)
        path = sources.ensure_dataset(cfg.dataset, out / "datasets", show_progress=False)  # shared, warm
        dataset = sources.open_dataset(cfg.dataset, path)

        t = time.perf_counter()
        for cand in cfg.candidates:
            score_candidate(cfg, cand.name, dataset, Path(tmp) / "lib" / cand.name)
        library = time.perf_counter() - t

        serial = cli_run(args.config, out, "runtime.max_workers=1", "runtime.show_progress=false")
        parallel = cli_run(args.config, out, f"name={cfg.name}-parallel", "runtime.show_progress=false")

    overhead = serial - library
    rows = [("library, serial (no Prefect, no MLflow)", library), ("rlformulate run, 1 worker", serial),
            (f"rlformulate run, {cfg.runtime.workers()} workers", parallel)]
    print(f"{'what':45s} {'wall s':>8s}")
    for what, wall in rows:
        print(f"{what:45s} {wall:8.1f}")
    print(f"orchestration overhead: {overhead:.1f} s = {100 * overhead / serial:.1f}% of the 1-worker run")
    print(json.dumps({"config": str(args.config), "library_s": round(library, 2), "cli_serial_s": round(serial, 2),
                      "cli_parallel_s": round(parallel, 2), "overhead_s": round(overhead, 2),
                      "overhead_share": round(overhead / serial, 4),
                      "parallel_speedup": round(serial / parallel, 3)}))


if __name__ == "__main__":
    main()
