"""scripts/pack_results.sh: the run directories into one tarball with a SHA-256 manifest that checks."""

from __future__ import annotations

import shutil
import subprocess
import tarfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_pack_results_archives_every_run_file_and_the_manifest_checks(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "pack_results.sh", tmp_path / "scripts")
    files = ["results/s/a__gp__seed0/run/checkpoint.pt", "results/s/a__gp__seed0/run/trajectories/t.npz",
             "results/t/b__gp__seed1/run/log.csv"]
    for i, name in enumerate(files):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_bytes(bytes([i]) * 100)
    (tmp_path / "results/s/a__gp__seed0/summary.json").write_text("{}")  # a table: not a run file
    out = subprocess.run(["bash", "scripts/pack_results.sh", "packed"], cwd=tmp_path, capture_output=True,
                         text=True, check=True).stdout
    assert "3 files of 2 run directories" in out
    with tarfile.open(tmp_path / "packed" / "results_runs.tar.gz") as tar:
        assert sorted(tar.getnames()) == sorted(files)
    subprocess.run(["sha256sum", "-c", "packed/results_runs.sha256"], cwd=tmp_path, check=True, capture_output=True)
    (tmp_path / files[0]).write_bytes(b"changed")
    check = subprocess.run(["sha256sum", "-c", "packed/results_runs.sha256"], cwd=tmp_path, capture_output=True)
    assert check.returncode != 0


def test_pack_results_without_run_directories_fails(tmp_path):
    (tmp_path / "scripts").mkdir()
    shutil.copy(ROOT / "scripts" / "pack_results.sh", tmp_path / "scripts")
    (tmp_path / "results").mkdir()
    res = subprocess.run(["bash", "scripts/pack_results.sh"], cwd=tmp_path, capture_output=True, text=True)
    assert res.returncode == 1 and "no run directories" in res.stderr
