"""Package hygiene: importing any module changes nothing in the process and warns only where a module is a
deprecated alias (the import graph, its layers and cycles: tests/test_layering.py)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("torchtraj", "approximators")
#: modules that run something when imported, by definition
SCRIPTS = {"torchtraj.__main__"}
#: deprecated aliases (kept for one release): module -> where its names live now; each warns on import
DEPRECATED_ALIASES = {"torchtraj.learning.rundir": "torchtraj.run.directory",
                      "torchtraj.learning.runinfo": "torchtraj.run.info"}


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
import json, os, sys, importlib, warnings
import matplotlib
matplotlib.use("svg")            # a backend nobody would force: any switch shows
# third-party libraries set variables of their own on import (Lightning, torch): not ours to judge
for dependency in ("torch", "lightning.pytorch", "gpytorch", "casadi", "jsonargparse", "pandas", "scipy.linalg",
                   "pytorch_kinematics", "tqdm.auto"):
    importlib.import_module(dependency)
before = dict(os.environ)
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    for name in json.loads(sys.argv[1]):
        importlib.import_module(name)
after = dict(os.environ)
changed = {k: [before.get(k), after.get(k)] for k in set(before) | set(after) if before.get(k) != after.get(k)}
ours = [[w.category.__name__, str(w.message)] for w in caught
        if str(w.message).startswith(("torchtraj", "approximators")) or "/torchtraj/" in w.filename
        or "/approximators/" in w.filename]
print(json.dumps({"changed": changed, "backend": matplotlib.get_backend(), "warnings": ours}))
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
    warned = {message.split()[0]: category for category, message in result["warnings"]}
    assert warned == dict.fromkeys(DEPRECATED_ALIASES, "DeprecationWarning"), result["warnings"]


@pytest.mark.parametrize("alias", sorted(DEPRECATED_ALIASES))
def test_a_deprecated_alias_warns_and_reexports_the_same_objects(alias):
    import importlib

    new = importlib.import_module(DEPRECATED_ALIASES[alias])
    with pytest.warns(DeprecationWarning, match=rf"^{alias} is deprecated.*torchtraj\.run"):
        module = importlib.reload(importlib.import_module(alias)) if alias in sys.modules \
            else importlib.import_module(alias)
    assert module.__all__ and all(getattr(module, name) is getattr(new, name) for name in module.__all__)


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
