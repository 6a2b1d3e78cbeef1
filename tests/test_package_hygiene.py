"""Package hygiene: importing any module changes nothing in the process, and imports form no cycle."""

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("torchtraj", "approximators")
#: modules that run something when imported, by definition
SCRIPTS = {"torchtraj.__main__"}


def package_modules() -> dict[str, Path]:
    """Every module of the packages: dotted name -> file."""
    out = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = path
    return out


_CHECK = r"""
import json, os, sys, importlib
import matplotlib
matplotlib.use("svg")            # a backend nobody would force: any switch shows
# third-party libraries set variables of their own on import (Lightning, torch): not ours to judge
for dependency in ("torch", "lightning.pytorch", "gpytorch", "casadi", "jsonargparse", "pandas", "scipy.linalg",
                   "pytorch_kinematics", "tqdm.auto"):
    importlib.import_module(dependency)
before = dict(os.environ)
for name in json.loads(sys.argv[1]):
    importlib.import_module(name)
after = dict(os.environ)
changed = {k: [before.get(k), after.get(k)] for k in set(before) | set(after) if before.get(k) != after.get(k)}
print(json.dumps({"changed": changed, "backend": matplotlib.get_backend()}))
"""


def test_importing_every_module_changes_neither_the_environment_nor_the_matplotlib_backend():
    names = [n for n in package_modules() if n not in SCRIPTS]
    assert "torchtraj.evaluation.plots" in names and "torchtraj.cli" in names
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_WAIT_POLICY", "OMP_NUM_THREADS", "MPLBACKEND")}
    env["PYTHONPATH"] = str(ROOT)
    out = subprocess.run([sys.executable, "-c", _CHECK, json.dumps(names)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["changed"] == {}, result["changed"]
    assert result["backend"].lower() == "svg"


def test_the_thread_settings_apply_explicitly(monkeypatch):
    from torchtraj.runtime import configure_threads

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # the user's own setting wins
    configure_threads(num_threads=1)
    assert os.environ["OMP_WAIT_POLICY"] == "PASSIVE" and os.environ["OMP_NUM_THREADS"] == "3"


def _worker_environment(_item):
    return os.environ.get("OMP_WAIT_POLICY"), os.environ.get("OMP_NUM_THREADS")


def test_process_workers_apply_the_thread_settings_before_their_tasks(monkeypatch):
    from torchtraj.parallel import ProcessExecutor, run_tasks

    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.setenv("PYTHONPATH", str(ROOT))
    results = run_tasks(_worker_environment, [0], ProcessExecutor(1))
    assert results == [("PASSIVE", "1")]
    assert "OMP_WAIT_POLICY" not in os.environ  # the parent is left alone


def import_graph() -> dict[str, set[str]]:
    """module -> the package modules it imports anywhere in its body (module level and inside
    functions): ``from a.b import c`` is an edge to ``a.b.c`` if that is a module, else to ``a.b``."""
    modules = package_modules()
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        edges = graph.setdefault(name, set())
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            targets = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    anchor = name.split(".") if is_package else name.split(".")[:-1]
                    anchor = anchor[: len(anchor) - (node.level - 1)]
                    base = ".".join(anchor + ([base] if base else []))
                targets = [f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base
                           for alias in node.names]
            for target in targets:
                while target and target not in modules:  # `import a.b.c` where c is an attribute
                    target = target.rpartition(".")[0]
                if target and target != name:
                    edges.add(target)
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of modules (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


def test_the_cycle_finder_finds_a_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_the_import_graph_sees_function_local_imports():
    graph = import_graph()
    assert "torchtraj.policy" in graph["torchtraj"]  # load_policy imports it inside the function


def test_the_packages_have_no_import_cycle():
    cycle = find_cycle(import_graph())
    assert cycle is None, " -> ".join(cycle)


def test_every_dependency_is_imported():
    """Each runtime dependency of pyproject.toml is imported somewhere in the packages."""
    import re

    import tomllib

    root = Path(__file__).resolve().parents[1]
    deps = tomllib.loads((root / "pyproject.toml").read_text())["project"]["dependencies"]
    modules = {"pyyaml": "yaml", "pytorch-kinematics": "pytorch_kinematics", "docstring-parser": "docstring_parser"}
    source = "\n".join(p.read_text() for pkg in ("torchtraj", "approximators") for p in (root / pkg).rglob("*.py"))
    for dep in deps:
        name = re.split(r"[\[<>=!~ ]", dep, maxsplit=1)[0].lower()
        module = modules.get(name, name.replace("-", "_"))
        assert re.search(rf"^\s*(import|from) {module}\b", source, re.M), f"{dep}: nothing imports {module}"
