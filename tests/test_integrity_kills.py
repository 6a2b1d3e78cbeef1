"""A kill at every write point loses nothing (issue 14, item 3).

Every file torchtraj writes is committed by one rename, ``torchtraj.io._commit``.  A fake
commit counts them and "kills" the writer at the k-th one (a ``BaseException`` that no
torchtraj code catches, leaving the temporary file behind as a real kill would); the run or
test set is then started again and must end with data identical to an uninterrupted one.
"""

import json
import os
import random
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

import torchtraj.io
from approximators import Approximator, ExactGP
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.ocp.store import MANIFEST, TrajectoryStore
from torchtraj.ocp.testsets import generate_testset
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

TIMINGS = ("solve_time", "fit_time", "strategy_time", "bookkeeping_time")
TESTSET = dict(name="distance_groups", n_per_group=1, seed=5, system="double_integrator", method="trapezoidal",
               intervals=8, executor="serial", progress=False)


class Killed(BaseException):
    """Stands for SIGKILL: nothing in torchtraj handles it."""


REAL_COMMIT = torchtraj.io._commit


class Writes:
    """Replaces ``torchtraj.io._commit``: counts commits, kills at commit number ``kill_at``."""

    def __init__(self, kill_at: int | None = None):
        self.kill_at, self.count = kill_at, 0
        self.real = REAL_COMMIT

    def __call__(self, tmp, path):
        self.count += 1
        if self.count == self.kill_at:
            shutil.copy(tmp, f"{tmp}.killed.tmp")  # the temporary file a kill leaves behind
            raise Killed(f"killed before committing {path}")
        self.real(tmp, path)


def _seed():  # what the CLI's seed_everything does before every start
    torch.manual_seed(0), np.random.seed(0), random.seed(0)


def _fit(run_dir):
    _seed()
    loop = LearningLoop(DoubleIntegrator(), ExactGP(max_iter=30, warm_max_iter=10), [HaltonStrategy(mu=0.3)],
                        run_dir, solver=HermiteSimpson(intervals=12), budget=2, progress=False, logger="none")
    return loop.run()


def _run_data(run_dir: Path) -> dict:
    store = TrajectoryStore(run_dir / "trajectories")
    entries = {k: {f: v for f, v in e.items() if f != "sha256"}  # npz bytes hold a time stamp
               for k, e in json.loads((run_dir / "trajectories" / MANIFEST).read_text())["entries"].items()}
    state = torch.load(run_dir / "checkpoint.pt", weights_only=True)
    records = [{k: v for k, v in r.items() if k not in TIMINGS} for r in state["records"]]
    approx = Approximator.load(run_dir / "approximator.pt")
    x = torch.tensor([[0.3, -0.2], [1.0, 0.5], [-2.0, 0.1]], dtype=torch.float64)
    return {"keys": store.keys(), "x": {k: store.read(k).x for k in store.keys()}, "entries": entries,
            "records": records, "x_train": approx.training_data[0], "u": approx.predict_mean(x),
            "files": sorted(state["files"]), "log_rows": (run_dir / "log.csv").read_text().count("\n")}


def _assert_same(got: dict, want: dict) -> None:
    assert got["keys"] == want["keys"] and got["entries"] == want["entries"]
    for key in want["x"]:
        np.testing.assert_array_equal(got["x"][key], want["x"][key])
    assert got["records"] == want["records"] and got["files"] == want["files"]
    assert torch.equal(got["x_train"], want["x_train"]) and torch.equal(got["u"], want["u"])
    assert got["log_rows"] == want["log_rows"]


def _stray(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*.tmp"))


@pytest.fixture(scope="module")
def fit_reference(tmp_path_factory):
    run = tmp_path_factory.mktemp("reference") / "run"
    counter = Writes()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(torchtraj.io, "_commit", counter)
        _fit(run)
    assert _stray(run) == []  # a clean exit leaves no temporary file
    return _run_data(run), counter.count


def test_fit_killed_at_every_write_resumes_to_identical_data(fit_reference, tmp_path, monkeypatch):
    want, n_writes = fit_reference
    assert n_writes >= 14  # lock info, manifest, and 6 writes per iteration
    for k in range(1, n_writes + 1):
        run = tmp_path / f"killed_at_{k}"
        monkeypatch.setattr(torchtraj.io, "_commit", Writes(kill_at=k))
        with pytest.raises(Killed):
            _fit(run)
        monkeypatch.setattr(torchtraj.io, "_commit", Writes())
        result = _fit(run)
        assert result.successes == 2, k
        assert _stray(run) == [], k
        _assert_same(_run_data(run), want)


def _testset_data(out: Path) -> dict:
    store = TrajectoryStore(out)
    entries = {k: {f: v for f, v in e.items() if f != "sha256"}
               for k, e in json.loads((out / MANIFEST).read_text())["entries"].items()}
    return {"keys": store.keys(), "entries": entries, "x": {k: store.read(k).x for k in store.keys()}}


def test_testset_killed_at_every_write_resumes_to_identical_data(tmp_path, monkeypatch):
    counter = Writes()
    monkeypatch.setattr(torchtraj.io, "_commit", counter)
    generate_testset(out=tmp_path / "reference", **TESTSET)
    want = _testset_data(tmp_path / "reference")
    assert len(want["keys"]) == 6 and _stray(tmp_path / "reference") == []
    groups = sorted({e["meta"]["group"] for e in want["entries"].values()})
    assert groups == ["d0.05", "d0.1", "d0.15", "d0.2", "d0.25", "d0.3"]
    for k in range(1, counter.count + 1):
        out = tmp_path / f"killed_at_{k}"
        monkeypatch.setattr(torchtraj.io, "_commit", Writes(kill_at=k))
        with pytest.raises(Killed):
            generate_testset(out=out, **TESTSET)
        monkeypatch.setattr(torchtraj.io, "_commit", Writes())
        generate_testset(out=out, **TESTSET)
        got = _testset_data(out)
        assert got["keys"] == want["keys"] and got["entries"] == want["entries"], k
        for key in want["x"]:
            np.testing.assert_array_equal(got["x"][key], want["x"][key])
        assert _stray(out) == [], k


def test_testset_killed_repeatedly_keeps_every_entrys_metadata(tmp_path, monkeypatch):
    out = tmp_path / "set"
    for kill_at in (4, 3, 3, 3):  # as the probe did: four kills during one generation
        monkeypatch.setattr(torchtraj.io, "_commit", Writes(kill_at=kill_at))
        with pytest.raises(Killed):
            generate_testset(out=out, **TESTSET)
    monkeypatch.setattr(torchtraj.io, "_commit", Writes())
    store = generate_testset(out=out, **TESTSET)
    assert len(store) == 6 and all(store.meta(k)["group"].startswith("d") for k in store.keys())
    assert not any(name.endswith(".tmp") for name in os.listdir(out))
