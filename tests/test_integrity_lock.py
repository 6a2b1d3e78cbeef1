"""One writer per run directory (issue 14, item 5): a second process fails at once, naming the holder."""

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from approximators import ExactGP
from torchtraj.errors import LockedError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.ocp.testsets import generate_testset
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

ROOT = Path(__file__).resolve().parents[1]
HOLD = ("import sys, time\nfrom torchtraj.dirlock import DirectoryLock\n"
        "lock = DirectoryLock(sys.argv[1]).acquire()\nprint('locked', flush=True)\ntime.sleep(600)\n")


def _env():
    return {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(ROOT)), "PYTHONWARNINGS": "ignore"}


@pytest.fixture
def held(tmp_path):
    """A directory locked by another process (yields the directory and that process)."""
    root = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(root)], stdout=subprocess.PIPE, text=True, env=_env())
    try:
        assert proc.stdout.readline().strip() == "locked"
        yield root, proc
    finally:
        proc.kill()
        proc.wait()


def _snapshot(root: Path) -> dict:
    return {p.relative_to(root).as_posix(): p.read_bytes() if p.is_file() else None for p in sorted(root.rglob("*"))}


def _loop(run_dir):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=20), [HaltonStrategy()], run_dir,
                        solver=HermiteSimpson(intervals=10), budget=1, progress=False, logger="none")


def test_a_second_process_fails_at_once_naming_the_holder_and_changes_nothing(held):
    root, proc = held
    before = _snapshot(root)
    with pytest.raises(LockedError, match=rf"in use by pid {proc.pid} on host {socket.gethostname()}"):
        _loop(root).run()
    with pytest.raises(LockedError, match=rf"pid {proc.pid}"):
        generate_testset(out=root, system="double_integrator", n_per_group=1, executor="serial", progress=False)
    assert _snapshot(root) == before
    # the kernel releases the lock with its holder, even after kill -9: the run then goes ahead
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert _loop(root).run().successes == 1
    assert not (root / ".torchtraj.lock.json").exists()  # the holder's record goes with a clean exit


def test_a_second_fit_command_exits_non_zero_naming_the_holder(held):
    root, proc = held
    config = ROOT / "configs" / "double_integrator_gp.yaml"
    cmd = [sys.executable, "-m", "torchtraj.cli", "fit", "--config", str(config),
           "--run.run_dir", str(root), "--run.progress", "false", "--run.logger", "none"]
    out = subprocess.run(cmd, capture_output=True, text=True, env=_env(), timeout=600)
    assert out.returncode != 0
    assert "LockedError" in out.stderr and f"in use by pid {proc.pid}" in out.stderr
    assert not (root / "config.yaml").exists() and not (root / "run.json").exists()
