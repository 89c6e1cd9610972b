"""The 4-candidate study on Dask with 1 and 2 workers, beside the process runner, in one run.

The quick Lunar Lander study with a fourth candidate (S_vel: velocities and legs, no position or
angle) and a smaller training budget, on the same already collected dataset, run by the command
line three times: ``runtime.task_runner=process`` with 2 workers, then ``dask`` on a
``distributed.LocalCluster`` of 1 and of 2 worker processes (one thread each). Each run has its
own study name, so nothing is reused between them. Wall time is the whole ``rlformulate run``
(Prefect API, cluster start, MLflow, champion registration); the fan-out is the first candidate's
start to the last one's end, from the child runs. Prints a table, then one JSON line.
Targets (issue 16): Dask 2 workers >= 1.8x Dask 1 worker, and within 10% of the process runner.

    python bench/dask_fanout.py [--config configs/lunarlander/state_space.quick.yaml] [--steps 8000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
FOURTH = {"name": "S_vel", "features": ["vx", "vy", "angular_velocity", "left_leg", "right_leg"]}
MODES = [  # (label, overrides)
    ("process, 2 workers", ["runtime.task_runner=process", "runtime.max_workers=2"]),
    ("dask, 1 worker", ["runtime.task_runner=dask", "runtime.dask.n_workers=1"]),
    ("dask, 2 workers", ["runtime.task_runner=dask", "runtime.dask.n_workers=2"]),
]


def study_config(base: Path, steps: int, dst: Path) -> Path:
    raw = yaml.safe_load(base.read_text())
    raw["candidates"] = raw["candidates"][:3] + [FOURTH]
    raw["train"].update(n_steps=steps, n_steps_per_epoch=steps // 2)
    raw["ope"]["fqe"].update(n_steps=steps, n_steps_per_epoch=steps // 2)
    raw["ground_truth"].update(episodes=6, n_envs=6)
    raw.setdefault("runtime", {})["show_progress"] = False
    dst.write_text(yaml.safe_dump(raw, sort_keys=False))
    return dst


def cli_run(config: Path, out: Path, name: str, sets: list[str]) -> tuple[float, dict]:
    args = [sys.executable, "-m", "rlformulate.cli", "run", str(config), "--output-dir", str(out), "--set", f"name={name}"]
    for s in sets:
        args += ["--set", s]
    t = time.perf_counter()
    proc = subprocess.run(args, cwd=out.parent, capture_output=True, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    wall = time.perf_counter() - t
    if proc.returncode != 0:
        sys.exit(f"rlformulate run ({' '.join(sets)}) failed:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return wall, json.loads((out / name / "result.json").read_text())


def fanout_span(out: Path, result: dict) -> float:
    """First candidate's start to last candidate's end (the child runs' times): the fan-out without the fixed costs."""
    from mlflow import MlflowClient

    runs = MlflowClient(f"sqlite:///{out / 'mlflow.db'}").search_runs(
        [result["mlflow"]["experiment_id"]], f"tags.mlflow.parentRunId = '{result['mlflow']['parent_run_id']}'")
    return (max(r.info.end_time for r in runs) - min(r.info.start_time for r in runs)) / 1000


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, default=ROOT / "configs/lunarlander/state_space.quick.yaml")
    p.add_argument("--steps", type=int, default=8000, help="CQL and FQE steps per candidate")
    args = p.parse_args()

    from rlformulate import load_config
    from rlformulate.data import sources

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "outputs"
        config = study_config(args.config, args.steps, Path(tmp) / "study.yaml")
        cfg = load_config(config)
        sources.ensure_dataset(cfg.dataset, out / "datasets", show_progress=False)  # collected once, outside the timings
        rows = []
        for i, (label, sets) in enumerate(MODES):
            wall, result = cli_run(config, out, f"bench-{i}", sets)
            cand = sum(c.get("wall_time_s", 0.0) for c in result["candidates"])
            rows.append({"mode": label, "wall_s": round(wall, 1), "fanout_s": round(fanout_span(out, result), 1),
                         "candidates_s": round(cand, 1)})
            print(f"  {label}: {wall:.1f} s", file=sys.stderr)

    figures = {}
    for key in ("wall_s", "fanout_s"):
        t = {r["mode"]: r[key] for r in rows}
        figures[key] = {"speedup_2_vs_1": round(t["dask, 1 worker"] / t["dask, 2 workers"], 3),
                        "dask_vs_process": round(t["dask, 2 workers"] / t["process, 2 workers"] - 1, 3)}
    print(f"{'runner':<20} {'wall (s)':>9} {'fan-out (s)':>12} {'sum of candidates (s)':>22}")
    for r in rows:
        print(f"{r['mode']:<20} {r['wall_s']:>9.1f} {r['fanout_s']:>12.1f} {r['candidates_s']:>22.1f}")
    for key, label in (("wall_s", "wall"), ("fanout_s", "fan-out")):
        f = figures[key]
        print(f"{label}: dask 2 vs 1 worker {f['speedup_2_vs_1']:.2f}x (target >= 1.8x); "
              f"dask vs process at 2 workers {f['dask_vs_process']:+.1%} (target within 10%)")
    print(json.dumps({"bench": "dask_fanout", "candidates": 4, "steps": args.steps, "cores": os.cpu_count(),
                      "runs": rows, **figures}))


if __name__ == "__main__":
    main()
