"""What the benchmarks measure about the machine and their own processes, from /proc.

``OthersCPU``: the CPU that processes outside the bench's tree used during a block (a
measurement is only valid where that is about 0). ``PeakRSS``: the peak resident memory
(VmHWM) of the bench's spawned worker processes. ``machine()``: the CPU model, core count and
torch threads to print beside the figures.
"""

from __future__ import annotations

import os
import platform
import threading
import time
from pathlib import Path


class OthersCPU:
    """CPU used by processes outside this bench's process tree while the block runs, in cores.

    ~0 on a quiet machine; 1.0 means another job took a whole core. Reported with every row so a
    contaminated measurement is visible as such.
    """

    hz = os.sysconf("SC_CLK_TCK")

    def __enter__(self):
        self._busy, self._own, self._t = _busy_jiffies(), _own_jiffies(), time.perf_counter()
        return self

    def __exit__(self, *exc):
        elapsed = time.perf_counter() - self._t
        others = (_busy_jiffies() - self._busy) - (_own_jiffies() - self._own)
        self.cores = max(0.0, others / self.hz / elapsed)


def _busy_jiffies() -> int:
    user, nice, system, _idle, _iowait, irq, softirq, steal = map(int, Path("/proc/stat").read_text().split()[1:9])
    return user + nice + system + irq + softirq + steal


def _own_jiffies() -> float:
    t = os.times()
    own = (t.user + t.system + t.children_user + t.children_system) * OthersCPU.hz  # self and reaped children
    for pid in _descendants(os.getpid()):
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            own += sum(int(f) for f in fields[11:15])  # utime, stime, cutime, cstime of a live descendant
        except (OSError, IndexError, ValueError):
            pass
    return own


class PeakRSS:
    """Polls /proc for the bench's worker processes (multiprocessing spawn) and keeps their VmHWM, MiB."""

    def __init__(self, interval: float = 0.25):
        self.peak: dict[int, float] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._poll, args=(interval,), daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()

    def _poll(self, interval: float) -> None:
        me = os.getpid()
        while not self._stop.is_set():
            for pid in _descendants(me):
                try:
                    cmd = Path(f"/proc/{pid}/cmdline").read_bytes()
                    if b"spawn_main" not in cmd:
                        continue
                    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                        if line.startswith("VmHWM:"):
                            self.peak[pid] = max(self.peak.get(pid, 0.0), int(line.split()[1]) / 1024)
                except OSError:
                    pass
            self._stop.wait(interval)


def _descendants(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                ppid = int(Path(entry, "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out



def machine() -> dict:
    import torch

    model = next((ln.split(":", 1)[1].strip() for ln in Path("/proc/cpuinfo").read_text().splitlines()
                  if ln.startswith("model name")), platform.processor())
    return {"nproc": os.cpu_count(), "cpu": model, "torch": torch.__version__,
            "torch_threads_default": torch.get_num_threads(), "loadavg_1m_at_start": round(os.getloadavg()[0], 2)}
