"""Training throughput: stock d3rlpy vs the platform's fast path vs a raw PyTorch update, and the study.

Everything is measured in one run, on one collected Lunar Lander table (heuristic controller
with epsilon-random mixing; 8-dim observations, 4 actions), with batch 128 and a 2x256 ReLU MLP:

1. stock d3rlpy ``fitter`` for DiscreteCQL and DiscreteFQE (``trainer: d3rlpy``), on 1 thread, and
   CQL on 2 threads;
2. the platform path (``trainer: fast``) through the same ``fit_cql`` / ``fit_fqe`` the study uses,
   eager (``compile: false``; fits under 30k steps) and compiled (``compile: true``; what
   ``compile: auto`` picks for longer fits, e.g. every paper-scale config); FQE evaluates the CQL
   policy through ``ProjectedPolicy``. ``cql_steps_per_s`` / ``fqe_steps_per_s`` and the ratios
   without ``eager`` in their name are the compiled path's;
3. raw PyTorch reference updates on 1 thread, tensors in memory: double DQN + CQL logsumexp term
   (the issue's reference) and, for FQE, the same network with the FQE target;
4. online Double DQN (the data collection's trainer), through ``bench/ddqn_throughput.py``'s runs:
   stock ``fit_online`` against the fast path, eager and compiled, 4 envs in lockstep, 1 thread;
5. the study: K candidates through the real Prefect flow (``flows.state_space``, one local API,
   MLflow on SQLite), ``runtime.max_workers=1`` then ``2``; peak RSS (VmHWM) of every worker.

The single-process measures run in interleaved rounds (3 in full mode), so a slow drift of the
machine hits every method alike; a row is the median over rounds, a ratio the median of the
rounds' paired ratios. Steps/s are steady-state: wall time between the end of a fit's first epoch
and the end of its last.
The "incl. setup" column divides all steps by the whole call's wall time instead (model building,
the sampler's tensor layout, FQE's one-off target actions and the per-epoch V(s0) included).
Every row also says how much CPU other processes on the machine used meanwhile (in cores): a
measurement is only valid where that is about 0. Prints a table, then one JSON line.

    python bench/train_throughput.py [--quick]

Run the full mode on a quiet machine: the numbers are wall-clock rates.
"""

from __future__ import annotations

import argparse
import copy
import json
import resource
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench/procstat.py
import ddqn_throughput  # noqa: E402  # bench/ddqn_throughput.py: online DDQN through the collector's own code
from procstat import OthersCPU, PeakRSS, machine  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # flows/ and tasks/ are importable from a source checkout
QUICK_CONFIG = ROOT / "configs/lunarlander/state_space.quick.yaml"

SIZES = {  # steps per epoch, epochs per fit (the first is warm-up), interleaved rounds, data, study budget and size
    "full": dict(epoch=1000, epochs=3, rounds=3, ref_steps=2000, episodes=(120, 40, 40), study_steps=10000, study_k=4),
    "quick": dict(epoch=200, epochs=3, rounds=1, ref_steps=500, episodes=(30, 10, 10), study_steps=600, study_k=2),
}
CANDIDATES = [
    "{name: S_orig, features: [x, y, vx, vy, angle, angular_velocity, left_leg, right_leg]}",
    "{name: S_less, features: [vx, vy, angle, angular_velocity, left_leg, right_leg]}",
    "{name: S_pos, features: [x, y, vx, vy, angle, angular_velocity]}",
    "{name: S_legs, features: [x, y, vx, vy, left_leg, right_leg]}",
]


def overrides(size: dict, k: int, steps: int, name: str) -> list[str]:
    a, b, c = size["episodes"]
    return [
        f"name={name}",
        f"dataset.collect.behavior=[{{policy: heuristic, epsilon: 0.1, episodes: {a}}}, "
        f"{{policy: heuristic, epsilon: 0.5, episodes: {b}}}, {{policy: random, episodes: {c}}}]",
        f"candidates=[{', '.join(CANDIDATES[:k])}]",
        f"train.n_steps={steps}", f"train.n_steps_per_epoch={steps // 2}", "train.batch_size=128",
        f"ope.fqe.n_steps={steps}", f"ope.fqe.n_steps_per_epoch={steps // 2}", "ope.fqe.batch_size=128",
        "train.hidden_units=[256, 256]", "ope.fqe.hidden_units=[256, 256]",
        "ope.bootstrap.n_resamples=200", "ground_truth.episodes=2", "ground_truth.n_envs=2",
        "runtime.show_progress=false", "runtime.torch_threads=1", "runtime.task_runner=process",
    ]


class EpochClock:
    """A d3rlpy LoggerAdapterFactory that timestamps the end of every epoch (no output)."""

    def __init__(self):
        self.t: list[float] = []

    def create(self, algo, experiment_name, n_steps_per_epoch):
        return self

    def after_write_metric(self, epoch, step):
        self.t.append(time.perf_counter())

    def write_params(self, params): ...
    def before_write_metric(self, epoch, step): ...
    def write_metric(self, epoch, step, name, value): ...
    def save_model(self, epoch, algo): ...
    def watch_model(self, epoch, step): ...
    def close(self): ...

    def rate(self, steps_per_epoch: int) -> float:
        return steps_per_epoch * (len(self.t) - 1) / (self.t[-1] - self.t[0])


def timed(fn, steps_per_epoch: int) -> tuple[object, float, float]:
    """Run ``fn(clock)``; returns (its result, steady steps/s after the first epoch, steps/s over the whole call)."""
    clock = EpochClock()
    start = time.perf_counter()
    out = fn(clock)
    whole = steps_per_epoch * len(clock.t) / (time.perf_counter() - start)
    return out, clock.rate(steps_per_epoch), whole


def reference_cql(tables: dict, steps: int, gamma: float, alpha: float, target_every: int,
                  fused_adam: bool = False) -> float:
    """Raw PyTorch double DQN + CQL update, batch 128, 2x256, tensors in memory; steps/s.

    Plain ``torch.optim.Adam`` is the reference; ``fused_adam`` gives the same update with the
    fused kernel the platform uses, to show what is left between the two.
    """
    import torch
    import torch.nn.functional as F

    def loss(q, q_t, o, n, a, r, d):
        with torch.no_grad():
            y = r + gamma * (1 - d) * q_t(n).gather(1, q(n).argmax(1, keepdim=True))
        values = q(o)
        q_a = values.gather(1, a)
        return F.smooth_l1_loss(q_a, y) + alpha * (torch.logsumexp(values, 1, keepdim=True) - q_a).mean()

    return reference_rate(tables, steps, 5e-5, target_every, loss, fused_adam)


def reference_fqe(tables: dict, steps: int, gamma: float, target_every: int) -> float:
    """Raw PyTorch FQE update (greedy target policy on projected observations); steps/s."""
    import torch
    import torch.nn.functional as F

    index = torch.arange(tables["obs"].shape[1])
    policy = mlp(tables["obs"].shape[1], 4).requires_grad_(False)

    def loss(q, q_t, o, n, a, r, d):
        with torch.no_grad():
            a_next = policy(n.index_select(1, index)).argmax(1, keepdim=True)
            y = r + gamma * (1 - d) * q_t(n).gather(1, a_next)
        return F.smooth_l1_loss(q(o).gather(1, a), y)

    return reference_rate(tables, steps, 1e-4, target_every, loss)


def reference_rate(tables: dict, steps: int, lr: float, target_every: int, loss_fn, fused_adam: bool = False) -> float:
    """Steps/s of a raw update: a uniform batch of 128 from the tensors, ``loss_fn``, Adam, hard target sync."""
    import torch

    obs, nxt, act, rew, term = (tables[k] for k in ("obs", "next", "act", "rew", "term"))
    q = mlp(obs.shape[1], 4)
    q_t = copy.deepcopy(q)
    opt = torch.optim.Adam(q.parameters(), lr=lr, fused=fused_adam or None)

    def step(i: int) -> float:
        idx = torch.randint(0, len(obs), (128,))
        loss = loss_fn(q, q_t, obs[idx], nxt[idx], act[idx], rew[idx], term[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if i % target_every == 0:
            q_t.load_state_dict(q.state_dict())
        return loss.item()

    return loop_rate(step, steps)


def mlp(d_in: int, d_out: int):
    from torch import nn

    return nn.Sequential(nn.Linear(d_in, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, d_out))


def loop_rate(step, steps: int) -> float:
    for i in range(min(100, steps // 5)):  # warm-up
        step(i)
    t = time.perf_counter()
    for i in range(steps):
        step(i)
    return steps / (time.perf_counter() - t)


def run_study(cfg, out: Path, uri: str) -> tuple[float, dict[int, float]]:
    """The real flow, as ``rlformulate run`` runs it (the local API is already up). Wall s, peak RSS by worker."""
    from rlformulate.flows.state_space import run_state_space_study

    t = time.perf_counter()
    with PeakRSS() as rss:
        state = run_state_space_study(cfg, out, uri, (out / "mlartifacts").as_uri())
    wall = time.perf_counter() - t
    result = state.result()
    failed = [c["name"] for c in result["candidates"] if c["status"] != "finished"]
    if failed:
        sys.exit(f"study {cfg.name}: candidates failed: {failed}")
    return wall, rss.peak


def drain_prefect() -> None:
    """Flush Prefect's log and event workers; after the local API stops they would retry for a minute."""
    from prefect.events.worker import EventsWorker
    from prefect.logging.handlers import APILogWorker

    APILogWorker.drain_all(timeout=10)
    EventsWorker.drain_all(timeout=10)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="small budgets: a smoke check in under 2 minutes")
    p.add_argument("--no-study", action="store_true", help="skip the study-level (Prefect flow) measure")
    args = p.parse_args()
    mode = "quick" if args.quick else "full"
    size = SIZES[mode]
    began = time.perf_counter()
    info = machine()
    if info["loadavg_1m_at_start"] > 0.5:
        print(f"warning: load average {info['loadavg_1m_at_start']} at start; other work on the machine skews "
              f"every rate below", file=sys.stderr)

    with tempfile.TemporaryDirectory(prefix="rlf-bench-") as tmp:
        out = Path(tmp) / "outputs"
        from rlformulate.flows.settings import configure_prefect

        configure_prefect(out)  # before Prefect is imported; a throwaway PREFECT_HOME

        import torch

        from rlformulate import load_config
        from rlformulate.data import sources
        from rlformulate.data.table import to_mdp_dataset
        from rlformulate.formulation.spaces import offline_observations
        from rlformulate.ope.fqe.fit import fit_fqe
        from rlformulate.policies.wrappers import ProjectedPolicy
        from rlformulate.studies.state_space import plan_study
        from rlformulate.training.cql import fit_cql
        from rlformulate.training.epochs import quiet_d3rlpy_logs
        from rlformulate.training.fast import TransitionSampler

        quiet_d3rlpy_logs()
        cfg = load_config(QUICK_CONFIG, overrides(size, 1, size["epoch"] * size["epochs"], "bench-throughput"))
        path = sources.ensure_dataset(cfg.dataset, out / "datasets", show_progress=False)  # shared with the study
        dataset = sources.open_dataset(cfg.dataset, path)
        plan = plan_study(cfg, dataset)
        obs = offline_observations(plan.spaces["S_orig"], dataset.frame, cfg.seed)  # (N, 8)
        mdp = to_mdp_dataset(obs, dataset, plan.reward.relabel(dataset))
        init = obs[dataset.initial_rows()]
        e = size["epoch"]
        n = e * size["epochs"]
        cql_cfg = cfg.train.model_copy(update={"n_steps": n, "n_steps_per_epoch": e})
        fqe_cfg = cfg.ope.fqe.model_copy(update={"n_steps": n, "n_steps_per_epoch": e})
        runs: dict[str, list[tuple[float, float | None, float]]] = {}  # key -> per round (steps/s, incl. setup, others)

        def measure(key: str, fn) -> object:
            with OthersCPU() as others:
                out, rate, whole = fn()
            runs.setdefault(key, []).append((rate, whole, others.cores))
            return out

        def settings(trainer: str) -> dict:  # trainer: d3rlpy (stock), fast (eager), compiled (fast + compile)
            return {"trainer": "d3rlpy" if trainer == "d3rlpy" else "fast", "compile": trainer == "compiled"}

        def cql(trainer: str, threads: int, epochs: int = size["epochs"]):
            torch.set_num_threads(threads)
            c = cql_cfg.model_copy(update={**settings(trainer), "n_steps": e * epochs})
            return measure(f"cql_{trainer}_{threads}t", lambda: timed(
                lambda clock: fit_cql(mdp, c, cfg.gamma, cfg.seed, logger_adapter=clock), e))

        def fqe(policy, trainer: str):
            torch.set_num_threads(1)
            c = fqe_cfg.model_copy(update=settings(trainer))
            measure(f"fqe_{trainer}_1t", lambda: timed(
                lambda clock: fit_fqe(policy, mdp, c, cfg.gamma, cfg.seed, init, logger_adapter=clock), e))

        def ddqn(method: str) -> None:  # stock fit_online vs the fast path, 4 envs in lockstep
            torch.set_num_threads(1)
            with OthersCPU() as others:
                rate, whole, _ = ddqn_throughput.run(method, ddqn_throughput.SIZES[mode], 4)
            runs.setdefault(f"ddqn_{method}", []).append((rate, whole, others.cores))

        def reference(key: str, fn) -> None:
            torch.set_num_threads(1)
            measure(key, lambda: (None, fn(), None))

        t = time.perf_counter()
        tables = vars(TransitionSampler(mdp))
        layout_s = time.perf_counter() - t
        tables = {"obs": tables["observations"], "next": tables["next_observations"],
                  "act": tables["actions"].long(), "rew": tables["rewards"], "term": tables["terminals"]}
        torch.manual_seed(0)
        alpha, cql_sync, fqe_sync = cql_cfg.alpha, cql_cfg.target_update_interval, fqe_cfg.target_update_interval
        policy = None
        for _ in range(size["rounds"]):  # interleaved rounds: slow drifts of the machine hit every method alike
            reference("ref_cql", lambda: reference_cql(tables, size["ref_steps"], cfg.gamma, alpha, cql_sync))
            reference("ref_fqe", lambda: reference_fqe(tables, size["ref_steps"], cfg.gamma, fqe_sync))
            reference("ref_cql_fused", lambda: reference_cql(tables, size["ref_steps"], cfg.gamma, alpha, cql_sync,
                                                             fused_adam=True))
            cql("d3rlpy", 1)
            algo = cql("fast", 1)
            cql("compiled", 1)
            policy = policy or ProjectedPolicy(algo, np.arange(obs.shape[1]))  # the union is S_orig itself here
            fqe(policy, "d3rlpy")
            fqe(policy, "fast")
            fqe(policy, "compiled")
            for method in ddqn_throughput.METHODS:  # stock, fast_eager, fast_compiled
                ddqn(method)
        if mode == "full":
            cql("d3rlpy", 2)  # for FACTS.md's 2-thread numbers; one round
            cql("fast", 2)
            cql("compiled", 2)
        torch.set_num_threads(1)

        study = {}
        if not args.no_study:
            from rlformulate.flows.runtime import local_api

            k, steps = size["study_k"], size["study_steps"]
            uri = f"sqlite:///{out / 'mlflow.db'}"
            with local_api():
                walls, peaks, study_others = {}, {}, {}
                for workers in (1, 2):
                    scfg = load_config(QUICK_CONFIG, overrides(size, k, steps, f"bench-study-w{workers}")
                                       + [f"runtime.max_workers={workers}"])
                    with OthersCPU() as others:
                        walls[workers], peaks[workers] = run_study(scfg, out, uri)
                    study_others[workers] = others.cores
                drain_prefect()  # send queued logs and events while the API is still up
            study = {"study_candidates": k, "study_steps_per_candidate": {"cql": steps, "fqe": steps},
                     "study_serial_s": round(walls[1], 2), "study_parallel_s": round(walls[2], 2),
                     "study_speedup": round(walls[1] / walls[2], 3),
                     "study_others_cpu_cores": {"serial": round(study_others[1], 2), "parallel": round(study_others[2], 2)},
                     "worker_peak_rss_mib": sorted(round(v, 1) for v in list(peaks[1].values()) + list(peaks[2].values()))}

    def med(key: str, i: int = 0) -> float | None:
        values = [run[i] for run in runs.get(key, []) if run[i] is not None]
        return float(np.median(values)) if values else None

    def ratio(a: str, b: str) -> float:  # median over rounds of the paired ratio
        return round(float(np.median([x[0] / y[0] for x, y in zip(runs[a], runs[b])])), 3)

    def r(x):
        return None if x is None else round(x, 1)

    result = {
        "mode": mode, **info, "n_transitions": mdp.transition_count, "batch_size": 128, "hidden_units": [256, 256],
        "rounds": size["rounds"], "sampler_layout_s": round(layout_s, 3),
        "cql_steps_per_s": r(med("cql_compiled_1t")), "fqe_steps_per_s": r(med("fqe_compiled_1t")),
        "cql_eager_steps_per_s": r(med("cql_fast_1t")), "fqe_eager_steps_per_s": r(med("fqe_fast_1t")),
        "cql_stock_steps_per_s": r(med("cql_d3rlpy_1t")), "fqe_stock_steps_per_s": r(med("fqe_d3rlpy_1t")),
        "cql_stock_2threads_steps_per_s": r(med("cql_d3rlpy_2t")), "cql_2threads_steps_per_s": r(med("cql_compiled_2t")),
        "cql_eager_2threads_steps_per_s": r(med("cql_fast_2t")),
        "reference_cql_steps_per_s": r(med("ref_cql")), "reference_fqe_steps_per_s": r(med("ref_fqe")),
        "reference_cql_fused_adam_steps_per_s": r(med("ref_cql_fused")),
        "cql_vs_stock": ratio("cql_compiled_1t", "cql_d3rlpy_1t"), "fqe_vs_stock": ratio("fqe_compiled_1t", "fqe_d3rlpy_1t"),
        "cql_vs_reference": ratio("cql_compiled_1t", "ref_cql"), "fqe_vs_reference": ratio("fqe_compiled_1t", "ref_fqe"),
        "fqe_vs_cql_reference": ratio("fqe_compiled_1t", "ref_cql"),
        "cql_vs_reference_fused_adam": ratio("cql_compiled_1t", "ref_cql_fused"),
        "cql_eager_vs_stock": ratio("cql_fast_1t", "cql_d3rlpy_1t"), "fqe_eager_vs_stock": ratio("fqe_fast_1t", "fqe_d3rlpy_1t"),
        "cql_eager_vs_reference": ratio("cql_fast_1t", "ref_cql"), "fqe_eager_vs_reference": ratio("fqe_fast_1t", "ref_fqe"),
        "ddqn_steps_per_s": r(med("ddqn_fast_compiled")), "ddqn_eager_steps_per_s": r(med("ddqn_fast_eager")),
        "ddqn_stock_steps_per_s": r(med("ddqn_stock")),
        "ddqn_vs_stock": ratio("ddqn_fast_compiled", "ddqn_stock"), "ddqn_eager_vs_stock": ratio("ddqn_fast_eager", "ddqn_stock"),
        "incl_setup_steps_per_s": {k: r(med(k, 1)) for k in runs if not k.startswith("ref")},
        "others_cpu_cores_max": {k: round(max(run[2] for run in v), 2) for k, v in runs.items()},
        "per_round_steps_per_s": {k: [r(run[0]) for run in v] for k, v in runs.items()},
        "per_round_others_cpu_cores": {k: [round(run[2], 2) for run in v] for k, v in runs.items()},
        **study,
        "bench_peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1),
        "wall_s": round(time.perf_counter() - began, 1),
    }
    result["targets"] = {
        "cql_2x_stock": result["cql_vs_stock"] >= 2, "fqe_2x_stock": result["fqe_vs_stock"] >= 2,
        "cql_80pct_reference": result["cql_vs_reference"] >= 0.8,
        "fqe_80pct_reference": result["fqe_vs_reference"] >= 0.8,
        "eager_cql_2x_stock": result["cql_eager_vs_stock"] >= 2, "eager_fqe_2x_stock": result["fqe_eager_vs_stock"] >= 2,
        "ddqn_2x_stock": result["ddqn_vs_stock"] >= 2,
        **({"study_speedup_1.8x": result["study_speedup"] >= 1.8} if study else {}),
    }

    print(f"\n{mode} mode on {info['nproc']} x {info['cpu']}, torch {info['torch']}, "
          f"{mdp.transition_count} transitions, batch 128, 2x256 MLP (load avg at start {info['loadavg_1m_at_start']})")
    labels = {
        "ref_cql": "raw PyTorch reference, CQL (double DQN + logsumexp), 1 thread",
        "ref_fqe": "raw PyTorch reference, FQE, 1 thread",
        "ref_cql_fused": "raw PyTorch reference, CQL, fused Adam, 1 thread",
        "cql_d3rlpy_1t": "CQL  stock d3rlpy fit, 1 thread", "cql_fast_1t": "CQL  platform, eager, 1 thread",
        "cql_compiled_1t": "CQL  platform, compiled, 1 thread",
        "fqe_d3rlpy_1t": "FQE  stock d3rlpy fit, 1 thread", "fqe_fast_1t": "FQE  platform, eager, 1 thread",
        "fqe_compiled_1t": "FQE  platform, compiled, 1 thread",
        "cql_d3rlpy_2t": "CQL  stock d3rlpy fit, 2 threads", "cql_fast_2t": "CQL  platform, eager, 2 threads",
        "cql_compiled_2t": "CQL  platform, compiled, 2 threads",
        "ddqn_stock": "DDQN stock d3rlpy fit_online, 1 env, 1 thread",
        "ddqn_fast_eager": "DDQN platform, eager, 4 envs, 1 thread",
        "ddqn_fast_compiled": "DDQN platform, compiled, 4 envs, 1 thread",
    }
    print(f"{'what (median over rounds)':60s} {'steps/s':>8s} {'range':>13s} {'incl. setup':>11s} {'others CPU':>10s}")
    for key, label in labels.items():
        if key in runs:
            rates = [run[0] for run in runs[key]]
            whole = med(key, 1)
            print(f"{label:60s} {med(key):8.1f} {min(rates):6.0f}-{max(rates):<6.0f} "
                  f"{'' if whole is None else f'{whole:.1f}':>11s} {result['others_cpu_cores_max'][key]:10.2f}")
    print(f"(the fast sampler's one-off tensor layout of the table took {layout_s:.3f} s)")
    print(f"{'ratios':66s}")
    for key in ("cql_vs_stock", "fqe_vs_stock", "cql_vs_reference", "fqe_vs_reference", "fqe_vs_cql_reference",
                "cql_vs_reference_fused_adam", "cql_eager_vs_stock", "fqe_eager_vs_stock", "cql_eager_vs_reference",
                "fqe_eager_vs_reference", "ddqn_vs_stock", "ddqn_eager_vs_stock"):
        print(f"  {key:64s} {result[key]:8.3f}")
    if study:
        print(f"study, {study['study_candidates']} candidates x ({steps} CQL + {steps} FQE steps): "
              f"1 worker {study['study_serial_s']:.1f} s, 2 workers {study['study_parallel_s']:.1f} s, "
              f"speedup {study['study_speedup']:.2f}x; worker peak RSS (MiB) {study['worker_peak_rss_mib']}; "
              f"others' CPU {study['study_others_cpu_cores']} cores")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
