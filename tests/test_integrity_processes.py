"""Processes (issue 30, item 5): pool workers end with the process that started them (a killed
``torchtraj study`` leaves no worker running), and a study whose cells fail exits non-zero."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from torchtraj.cli import domain_errors, main

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"


def _report_pid(folder: str) -> dict:
    """Pool initialiser of the test: leaves ``<pid>.pid`` in ``folder``."""
    (Path(folder) / f"{os.getpid()}.pid").write_text("")
    return {}


def _sleep_long(state: dict, item: int) -> int:
    time.sleep(300)
    return item


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie nobody reaps yet counts as ended)."""
    try:
        import psutil
    except ImportError:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True
    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _kill_the_parent_and_check_the_workers_end(script: str, folder: Path, workers: int, within_s: float) -> None:
    """Start ``script`` (argument: ``folder``), wait for ``workers`` pid files, SIGKILL the script's
    process and check that every worker has ended ``within_s`` seconds later."""
    parent = subprocess.Popen([sys.executable, "-c", script, str(folder)], cwd=ROOT, env={**os.environ,
                              "PYTHONWARNINGS": "ignore"})
    pids: list[int] = []
    try:
        deadline = time.monotonic() + 240  # spawned workers import torch: slow on a busy machine
        while len(pids) < workers:
            assert parent.poll() is None, f"the parent process ended early (exit {parent.returncode})"
            assert time.monotonic() < deadline, "the workers did not start"
            time.sleep(0.2)
            pids = [int(p.stem) for p in folder.glob("*.pid")]
        assert all(_alive(pid) for pid in pids)
        parent.kill()  # SIGKILL: nothing of the parent's clean-up runs
        parent.wait()
        deadline = time.monotonic() + within_s
        while any(_alive(pid) for pid in pids) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not [pid for pid in pids if _alive(pid)], "workers outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
        for pid in pids:  # only the processes this test started
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


POOL = """
import sys
from tests.test_integrity_processes import _report_pid, _sleep_long
from torchtraj.parallel import ProcessExecutor, run_tasks
run_tasks(_sleep_long, [0, 1], ProcessExecutor(2), init=_report_pid, init_args=(sys.argv[1],))
"""


def test_pool_workers_end_when_the_main_process_is_killed(tmp_path):
    _kill_the_parent_and_check_the_workers_end(POOL, tmp_path, workers=2, within_s=5)


# a child that only has the portable check (no prctl), started by the process the test kills
WATCHED_CHILD = """
import sys, time
from tests.test_integrity_processes import _report_pid
import torchtraj.runtime as runtime
runtime._parent_death_signal = lambda sig: False
runtime.end_with_parent(poll_s=0.2)
_report_pid(sys.argv[1])
time.sleep(300)
"""
PARENT_OF_WATCHED = f"""
import subprocess, sys, time
subprocess.Popen([sys.executable, "-c", {WATCHED_CHILD!r}, sys.argv[1]])
time.sleep(300)
"""


def test_without_prctl_the_polling_thread_ends_an_orphaned_worker(tmp_path):
    _kill_the_parent_and_check_the_workers_end(PARENT_OF_WATCHED, tmp_path, workers=1, within_s=5)



# --- a study whose cells fail -----------------------------------------------------------------
def test_a_study_whose_cell_fails_exits_non_zero_naming_the_cell(tmp_path, capsys):
    """The cell's fit cannot succeed ((4.9, 3.0) cannot stop inside the box; no failure tolerated):
    the settings parse, the cell fails inside its worker, the study command fails."""
    study = tmp_path / "study.yaml"
    study.write_text(yaml.safe_dump({
        "out": str(tmp_path / "out"), "base_configs": {"gp": str(CONFIGS / "double_integrator_gp.yaml")},
        "scenarios": {"full": str(CONFIGS / "scenarios" / "full.yaml")},
        "grid": [{"scenarios": ["full"], "approximators": ["gp"], "seeds": [0]}],
        "evaluations": {"groups": {"testset": str(tmp_path / "no_testset_needed")}},
        "fit_overrides": {"budget": 1, "max_failures": 0, "solver.init_args.intervals": 10,
                          "problem": {"x_start": [4.9, 3.0]}},
        "executor": "serial"}))
    with pytest.raises(SystemExit) as exit_info, domain_errors():
        main(["study", "--config", str(study)])
    assert exit_info.value.code != 0
    err = capsys.readouterr().err
    assert "CellsFailedError: 1 of 1 cells of the study failed: full__gp__seed0" in err
    assert f"their errors are in {tmp_path / 'out' / 'cells.json'}" in err and "NoSuccessError" in err
    records = json.loads((tmp_path / "out" / "cells.json").read_text())
    assert [r["name"] for r in records] == ["full__gp__seed0"] and "NoSuccessError" in records[0]["error"]
