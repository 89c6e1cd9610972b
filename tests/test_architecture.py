"""The package's shape: no import cycles, flows and tasks installed under rlformulate, contracts kept."""

import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import grimp
import pytest

ROOT = Path(__file__).resolve().parents[1]


def _cycles(graph) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan), i.e. the import cycles."""
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    sys.setrecursionlimit(10_000)
    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return out


def test_no_import_cycle_among_modules_function_level_imports_included():
    graph = grimp.build_graph("rlformulate", exclude_type_checking_imports=True)
    assert "rlformulate.flows.state_space" in graph.modules and "rlformulate.tasks.state_space" in graph.modules
    assert _cycles(graph) == []


def test_cycle_finder_finds_a_cycle():
    class Graph:  # a -> b -> c -> a, and d -> a
        edges = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
        modules = set(edges)

        def find_modules_directly_imported_by(self, m):
            return self.edges[m]

    assert _cycles(Graph()) == [["a", "b", "c"]]


def test_architecture_contracts_are_kept():
    proc = subprocess.run([str(Path(sys.executable).parent / "lint-imports"), "--no-cache"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout


def test_pyproject_lists_every_package():
    """The explicit package list (needed by the package-dir mapping of flows/ and tasks/) misses none."""
    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    on_disk = {".".join(p.parent.relative_to(ROOT / "src").parts) for p in (ROOT / "src").rglob("__init__.py")
               if "__pycache__" not in p.parts}
    assert listed == on_disk | {"rlformulate.flows", "rlformulate.tasks"}


def test_flows_and_tasks_import_only_under_rlformulate(tmp_path):
    code = ("import importlib.util as u, rlformulate.flows.state_space, rlformulate.tasks.state_space; "
            "print(u.find_spec('flows'), u.find_spec('tasks'))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.split() == ["None", "None"]


@pytest.mark.slow
def test_wheel_installs_a_single_top_level_package(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "-w", str(tmp_path), str(ROOT)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (wheel,) = tmp_path.glob("rlformulate-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {"rlformulate", wheel.name.split("-py3")[0] + ".dist-info"}
    for module in ("rlformulate/flows/state_space.py", "rlformulate/flows/run.py", "rlformulate/tasks/dataset.py",
                   "rlformulate/studies/reward/separation.py"):
        assert module in names


def test_public_api_names_resolve_and_no_submodule_shadows_them():
    import importlib
    import pkgutil
    import types

    import rlformulate

    for info in pkgutil.walk_packages(rlformulate.__path__, "rlformulate."):
        importlib.import_module(info.name)  # a submodule named like an export would replace it on the package
    for name in rlformulate.__all__:
        value = getattr(rlformulate, name)
        assert name == "envs" or not isinstance(value, types.ModuleType), f"rlformulate.{name} is a module"
    assert callable(rlformulate.load_config) and callable(rlformulate.run_study)
