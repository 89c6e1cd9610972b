"""What Dask's ``MALLOC_TRIM_THRESHOLD_=65536`` costs a PyTorch Q-update (issue 16).

Dask's nanny sets that variable in every worker it spawns. Setting any glibc malloc threshold
turns off the dynamic mmap threshold, so each tensor of 128 KiB or more is mmapped and unmapped
again on every step. This runs one double-DQN + CQL-style update (2x256 MLP, Adam, 1 thread) in
fresh subprocesses, with and without the variable, interleaved, and reports page faults and CPU
time per step from getrusage: counts of the process's own work, so the load of other processes
does not change them much (wall time is printed too, but it does). Prints a table, then one JSON line.

    python bench/malloc_trim.py [--batch 256] [--steps 3000] [--rounds 2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time, torch
torch.set_num_threads(1); torch.manual_seed(0)
B, N = int(sys.argv[1]), int(sys.argv[2])
def mlp(): return torch.nn.Sequential(torch.nn.Linear(8, 256), torch.nn.ReLU(), torch.nn.Linear(256, 256),
                                      torch.nn.ReLU(), torch.nn.Linear(256, 4))
net, tgt = mlp(), mlp()
opt = torch.optim.Adam(net.parameters(), 1e-4)
X, A, R = torch.randn(20000, 8), torch.randint(0, 4, (20000,)), torch.randn(20000)
def step():
    i = torch.randint(0, 20000, (B,))
    o, a, r = X[i], A[i], R[i]
    q = net(o)
    with torch.no_grad():
        y = r + 0.99 * tgt(o).max(1).values
    qa = q.gather(1, a[:, None])[:, 0]
    loss = ((qa - y) ** 2).mean() + (torch.logsumexp(q, 1) - qa).mean()
    opt.zero_grad(); loss.backward(); opt.step()
for _ in range(200): step()
r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
for _ in range(N): step()
r1, t1 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
print(json.dumps({"minflt": (r1.ru_minflt - r0.ru_minflt) / N, "user_ms": (r1.ru_utime - r0.ru_utime) * 1e3 / N,
                  "sys_ms": (r1.ru_stime - r0.ru_stime) * 1e3 / N, "wall_ms": (t1 - t0) * 1e3 / N}))
"""


def measure(batch: int, steps: int, trim: bool) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "MALLOC_TRIM_THRESHOLD_"}
    if trim:
        env["MALLOC_TRIM_THRESHOLD_"] = "65536"
    out = subprocess.run([sys.executable, "-c", CHILD, str(batch), str(steps)], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads(out.stdout)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args()
    rows = {"glibc default": [], "MALLOC_TRIM_THRESHOLD_=65536": []}
    for _ in range(a.rounds):
        rows["glibc default"].append(measure(a.batch, a.steps, trim=False))
        rows["MALLOC_TRIM_THRESHOLD_=65536"].append(measure(a.batch, a.steps, trim=True))
    med = {name: {k: statistics.median(r[k] for r in runs) for k in runs[0]} for name, runs in rows.items()}
    print(f"{'per update step (median of rounds)':36} {'page faults':>12} {'user ms':>8} {'sys ms':>8} {'wall ms':>8}")
    for name, m in med.items():
        print(f"{name:36} {m['minflt']:12.1f} {m['user_ms']:8.3f} {m['sys_ms']:8.3f} {m['wall_ms']:8.3f}")
    base, trim = med["glibc default"], med["MALLOC_TRIM_THRESHOLD_=65536"]
    cpu_ratio = (trim["user_ms"] + trim["sys_ms"]) / (base["user_ms"] + base["sys_ms"])
    print(f"CPU time per step with the variable: {cpu_ratio:.2f}x")
    print(json.dumps({"batch": a.batch, "steps": a.steps, "rounds": a.rounds, "median": med,
                      "cpu_time_ratio": round(cpu_ratio, 3), "loadavg_1m": os.getloadavg()[0]}))


if __name__ == "__main__":
    main()
