"""Collection quality: train a config's Double DQN alone and report its evaluation curve and best checkpoint.

Runs ``rlformulate.collect.ddqn.train_ddqn`` on the ``dataset.collect`` section of a study config
(with ``--set`` overrides, as ``rlformulate run`` takes them), writes the checkpoints and
``ddqn.json`` (the returned record plus the config) to ``--out``, and prints the greedy evaluation
curve, the training-episode return curve and the best checkpoint's returns, its own evaluation and
a hold-out evaluation on fresh seeds. One torch thread.

    python bench/ddqn_quality.py configs/lunarlander/state_space.yaml --out /tmp/ddqn \\
        [--set dataset.collect.ddqn.n_steps=100000 ...]
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE")
    args = p.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", stream=sys.stdout)

    import torch

    from rlformulate import load_config
    from rlformulate.collect.ddqn import train_ddqn
    from rlformulate.training.epochs import quiet_d3rlpy_logs

    quiet_d3rlpy_logs()
    torch.set_num_threads(1)
    cfg = load_config(Path(args.config), args.overrides).dataset.collect
    t = time.perf_counter()
    record = train_ddqn(cfg, args.out, show_progress=False)
    wall = time.perf_counter() - t
    (args.out / "ddqn.json").write_text(json.dumps({"config": cfg.model_dump(mode="json"), "wall_s": wall,
                                                    **record}, indent=1) + "\n")
    print("step  greedy eval (mean, sd)  training episodes ending in the interval (n, mean return)")
    train = {p["step"]: p for p in record.get("train_return_curve", [])}
    for point in record["eval_curve"]:
        tr = train.get(point["step"], {})
        mean = tr.get("return_mean")
        print(f"{point['step']:7d} {point['return_mean']:8.1f} {point['return_sd']:7.1f}   "
              f"{tr.get('episodes', '-')!s:>4s} {'-' if mean is None else f'{mean:8.1f}'}")
    best = record["checkpoints"]["ddqn_best"]
    print(f"best checkpoint: step {best['step']}, eval {best['return_mean']:.1f} (sd {best['return_sd']:.1f}), "
          f"hold-out {best['holdout_return_mean']:.1f} (sd {best['holdout_return_sd']:.1f}) over "
          f"{best['holdout_episodes']} episodes; {wall / 60:.1f} min, {record['fit_steps_per_s']:.0f} steps/s")


if __name__ == "__main__":
    main()
