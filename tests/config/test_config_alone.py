"""Config is data: reading it needs none of the libraries that act on it (issue 31)."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

# A finder in front of every other: importing one of these (or a submodule) raises ImportError, as
# where it is not installed. (Putting None in sys.modules instead trips scipy, which looks
# torch.Tensor up in sys.modules when it is there.)
BLOCKER = """
import sys
BLOCKED = ("d3rlpy", "torch", "prefect", "prefect_dask")
class Blocked:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked by the test")
sys.meta_path.insert(0, Blocked())
"""


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", BLOCKER + code], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_the_blocker_blocks():
    proc = _run("import torch")
    assert proc.returncode != 0 and "torch is blocked by the test" in proc.stderr


def test_config_and_every_shipped_config_load_without_d3rlpy_torch_or_prefect():
    code = """
import glob
import rlformulate.config
from rlformulate.studies import load_config
paths = sorted(glob.glob("configs/**/*.yaml", recursive=True))
kinds = {load_config(p).kind for p in paths}
for name in ("d3rlpy", "torch", "prefect"):
    assert name not in sys.modules, name
print(len(paths), sorted(kinds))
"""
    proc = _run(code)
    assert proc.returncode == 0, proc.stderr[-3000:]
    n, kinds = proc.stdout.split(" ", 1)
    assert int(n) == len(list((ROOT / "configs").rglob("*.yaml"))) >= 10
    assert kinds.strip() == "['online_eval', 'ope_quality', 'reward', 'state_space']"
