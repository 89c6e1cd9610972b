"""Online Double DQN throughput: stock d3rlpy ``fit_online`` vs the platform's fast path, in one run.

Each method trains DoubleDQN on Lunar Lander through the same code the collection runs
(``rlformulate.collect.ddqn``: ``_fit_stock`` for ``trainer: d3rlpy``, ``_fit_fast`` for
``trainer: fast``), with the paper-scale settings (batch 128, 2x256 ReLU MLP, lr 5e-5, one
gradient step per environment step, 1 torch thread), and no evaluations in between:

1. stock ``fit_online`` (one env, d3rlpy's ``ReplayBuffer``, ``explorer.sample`` per step);
2. the fast path, eager (``compile: false``);
3. the fast path, compiled (``compile: true``; what ``compile: auto`` picks for runs of 30k steps or
   more, e.g. the paper-scale config), with ``n_envs`` envs in lockstep.

Steps/s are steady-state: the wall time from environment step ``warmup`` (updates have started,
the compiled graph is built) to the last step, counted by a callback after every step. The
"incl. setup" figure divides all steps by the whole call (model building and compiling included).
The methods run in interleaved rounds so a slow drift of the machine hits each alike; a row is the
median over rounds, a ratio the median of the rounds' paired ratios. Every row says how much CPU
other processes used meanwhile (in cores): a measurement is only clean where that is about 0.
Prints a table, then one JSON line.

    python bench/ddqn_throughput.py [--quick] [--steps N] [--rounds R]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/procstat.py
from procstat import OthersCPU, machine  # noqa: E402

SIZES = {
    "full": dict(steps=4000, warmup=1500, update_start=500, rounds=3),
    "quick": dict(steps=1200, warmup=600, update_start=200, rounds=1),
}
METHODS = {  # key -> (trainer, compile)
    "stock": ("d3rlpy", False),
    "fast_eager": ("fast", False),
    "fast_compiled": ("fast", True),
}


class StepClock:
    """The collection's per-step callback, replaced by a clock: the time at step ``warmup`` and at the last step."""

    def __init__(self, warmup: int):
        self.warmup = warmup
        self.t_warm = self.t_last = None
        self.last = 0

    def __call__(self, algo, total_step: int) -> None:
        now = time.perf_counter()
        if total_step == self.warmup:
            self.t_warm = now
        self.t_last, self.last = now, total_step

    def rate(self) -> float:
        return (self.last - self.warmup) / (self.t_last - self.t_warm)


def run(method: str, size: dict, n_envs: int) -> tuple[float, float, float]:
    """(steady steps/s, steps/s incl. setup, others' CPU cores) of one training run."""
    import d3rlpy
    from d3rlpy.algos import DoubleDQNConfig, LinearDecayEpsilonGreedy
    from d3rlpy.models.encoders import VectorEncoderFactory

    from rlformulate.collect import CollectConfig, DDQNConfig
    from rlformulate.collect.ddqn import _fit_fast, _fit_stock

    trainer, compile_ = METHODS[method]
    d = DDQNConfig(n_steps=size["steps"], n_steps_per_epoch=size["steps"], eval_interval_steps=size["steps"],
                   avg_checkpoint_step=size["steps"], update_start_step=size["update_start"],
                   learning_rate=5e-5, batch_size=128, hidden_units=[256, 256], target_update_interval=500,
                   buffer_size=300_000, explore_decay_steps=100_000, trainer=trainer, compile=compile_,
                   n_envs=n_envs)
    cfg = CollectConfig(seed=0, ddqn=d, behavior=[{"policy": "ddqn_best", "episodes": 1}])
    d3rlpy.seed(cfg.seed)
    algo = DoubleDQNConfig(learning_rate=d.learning_rate, batch_size=d.batch_size, gamma=d.gamma,
                           target_update_interval=d.target_update_interval,
                           encoder_factory=VectorEncoderFactory(hidden_units=list(d.hidden_units))).create(device=False)
    explorer = LinearDecayEpsilonGreedy(start_epsilon=d.explore_start, end_epsilon=d.explore_end,
                                        duration=d.explore_decay_steps)
    clock = StepClock(size["warmup"])
    fit = _fit_fast if trainer == "fast" else _fit_stock
    with OthersCPU() as others:
        start = time.perf_counter()
        fit(algo, explorer, cfg, clock, show_progress=False)
        whole = size["steps"] / (time.perf_counter() - start)
    if clock.last != size["steps"]:
        sys.exit(f"{method}: the callback saw {clock.last} steps, not {size['steps']}")
    return clock.rate(), whole, others.cores


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small budget: a smoke check in about a minute")
    p.add_argument("--steps", type=int, help="environment steps per run (default: 4000; quick 1200)")
    p.add_argument("--rounds", type=int, help="interleaved rounds (default: 3; quick 1)")
    p.add_argument("--n-envs", type=int, default=4, help="envs in lockstep on the fast path (the config's default)")
    args = p.parse_args()
    mode = "quick" if args.quick else "full"
    size = dict(SIZES[mode])
    if args.steps:
        size["steps"] = args.steps
        size["warmup"] = min(size["warmup"], args.steps // 2)
    if args.rounds:
        size["rounds"] = args.rounds
    began = time.perf_counter()
    info = machine()
    if info["loadavg_1m_at_start"] > 0.5:
        print(f"warning: load average {info['loadavg_1m_at_start']} at start; other work on the machine skews "
              f"every rate below", file=sys.stderr)

    import torch

    from rlformulate.training.epochs import quiet_d3rlpy_logs

    quiet_d3rlpy_logs()
    torch.set_num_threads(1)
    runs: dict[str, list[tuple[float, float, float]]] = {}
    for _ in range(size["rounds"]):
        for method in METHODS:
            runs.setdefault(method, []).append(run(method, size, args.n_envs))

    def med(key: str, i: int = 0) -> float:
        return round(float(np.median([r[i] for r in runs[key]])), 1)

    def ratio(a: str, b: str) -> float:
        return round(float(np.median([x[0] / y[0] for x, y in zip(runs[a], runs[b])])), 3)

    result = {
        "mode": mode, **info, "steps": size["steps"], "steady_from_step": size["warmup"],
        "update_start_step": size["update_start"], "batch_size": 128, "hidden_units": [256, 256],
        "n_envs": args.n_envs, "rounds": size["rounds"], "torch_threads": 1,
        "ddqn_steps_per_s": med("fast_compiled"), "ddqn_eager_steps_per_s": med("fast_eager"),
        "ddqn_stock_steps_per_s": med("stock"),
        "ddqn_vs_stock": ratio("fast_compiled", "stock"), "ddqn_eager_vs_stock": ratio("fast_eager", "stock"),
        "incl_setup_steps_per_s": {k: med(k, 1) for k in runs},
        "others_cpu_cores_max": {k: round(max(r[2] for r in v), 2) for k, v in runs.items()},
        "per_round_steps_per_s": {k: [round(r[0], 1) for r in v] for k, v in runs.items()},
        "wall_s": round(time.perf_counter() - began, 1),
    }
    result["targets"] = {"ddqn_2x_stock": result["ddqn_vs_stock"] >= 2}
    labels = {"stock": "DDQN stock d3rlpy fit_online, 1 env", "fast_eager": f"DDQN platform, eager, {args.n_envs} envs",
              "fast_compiled": f"DDQN platform, compiled, {args.n_envs} envs"}
    print(f"\n{mode} mode on {info['nproc']} x {info['cpu']}, torch {info['torch']}, {size['steps']} env steps "
          f"(steady from {size['warmup']}), batch 128, 2x256 MLP, 1 thread (load avg at start "
          f"{info['loadavg_1m_at_start']})")
    print(f"{'what (median over rounds)':48s} {'steps/s':>8s} {'range':>13s} {'incl. setup':>11s} {'others CPU':>10s}")
    for key, label in labels.items():
        rates = [r[0] for r in runs[key]]
        print(f"{label:48s} {med(key):8.1f} {min(rates):6.0f}-{max(rates):<6.0f} {med(key, 1):11.1f} "
              f"{result['others_cpu_cores_max'][key]:10.2f}")
    print(f"  ddqn_vs_stock {result['ddqn_vs_stock']:.3f}, ddqn_eager_vs_stock {result['ddqn_eager_vs_stock']:.3f}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
