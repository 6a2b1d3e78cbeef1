"""The wheel is a package a user can take away: built from the sources, installed into a fresh
virtual environment outside the repository, it runs a tiny test set, fit and evaluation there from
the configurations it ships (`--config NAME`), with no file of the repository in reach.

The fresh environment gets torchtraj from the wheel (pip installs it, with its console script) and
the heavy dependencies (torch, CasADi, ...) from this environment's site-packages through a ``.pth``
line written after the install (so pip never sees them; a ``.pth`` file inside that folder, such as
the editable install's, is not processed): nothing is downloaded.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "torchtraj", "approximators", "configs")


def _run(args, cwd, env, timeout=300) -> str:
    done = subprocess.run(args, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert done.returncode == 0, f"{args}\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel, built from a copy of the sources (the working tree stays clean)."""
    src = tmp_path_factory.mktemp("src")
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, src / name, symlinks=True,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
        else:
            shutil.copy2(path, src / name)
    dist = tmp_path_factory.mktemp("dist")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-q",
          "-w", str(dist), str(src)], cwd=src, env=os.environ.copy())
    (built,) = dist.glob("torchtraj-*.whl")
    return built


def test_the_wheel_holds_the_configs_and_the_license(wheel):
    import zipfile

    from torchtraj import configfiles
    from torchtraj.version import __version__

    assert wheel.name.startswith(f"torchtraj-{__version__}-")
    names = set(zipfile.ZipFile(wheel).namelist())
    for config in configfiles.list_configs():
        assert f"torchtraj/configs/{config}.yaml" in names, config
    assert "torchtraj/systems/data/manutec_r3.urdf" in names
    assert f"torchtraj-{__version__}.dist-info/licenses/LICENSE" in names
    assert not any(n.startswith(("tests/", "results/", "configs/")) for n in names)


@pytest.mark.slow  # about 75 s of CPU: four processes that import torch, a build and an install
@pytest.mark.skipif(os.name == "nt", reason="POSIX venv layout")
def test_installed_wheel_runs_a_tiny_fit_and_evaluation_outside_the_repository(wheel, tmp_path):
    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(venv)], cwd=tmp_path, env=os.environ.copy())
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", "-q",
          str(wheel)], cwd=tmp_path, env=os.environ.copy())
    site = Path(_run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                     cwd=tmp_path, env=os.environ.copy()).strip())
    (site / "deps_from_the_test_environment.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    work = tmp_path / "work"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    env.update(MPLBACKEND="Agg", PATH=f"{venv / 'bin'}{os.pathsep}{env.get('PATH', '')}")
    where = _run([str(python), "-c", "import torchtraj, approximators; print(torchtraj.__file__); "
                  "print(approximators.__file__)"], cwd=work, env=env).split()
    assert all(Path(p).is_relative_to(site) for p in where), where
    torchtraj = str(venv / "bin" / "torchtraj")
    from torchtraj.version import __version__

    assert _run([torchtraj, "--version"], cwd=work, env=env).strip() == f"torchtraj {__version__}"
    assert "double_integrator_gp" in _run([torchtraj, "configs", "list"], cwd=work, env=env).split()
    _run([torchtraj, "testset", "--config", "testsets/double_integrator_tiny", "--out", "data/tiny",
          "--n_per_group", "1"], cwd=work, env=env)
    _run([torchtraj, "fit", "--config", "double_integrator_gp", "--budget", "2", "--run.run_dir", "runs/tiny",
          "--run.progress", "false", "--run.logger", "none", "--model.init_args.max_iter", "5"], cwd=work, env=env)
    _run([torchtraj, "evaluate", "--policy", "runs/tiny", "--testset", "data/tiny", "--out_dir", "runs/tiny/eval",
          "--progress", "false", "--n_plot", "1"], cwd=work, env=env)
    summary = json.loads((work / "runs" / "tiny" / "eval" / "summary.json").read_text())
    assert summary["overall"]["n"] == 6
    assert (work / "runs" / "tiny" / "config.yaml").is_file()
