"""TrajectoryStore: exact round trips, provenance, atomic writes, clear errors on corruption."""

import dataclasses
import json
import os

import numpy as np
import pytest

import torchtraj.ocp.store as store_module
from tests.test_integrity_settings import snapshot
from torchtraj.errors import ConfigError, StoreError
from torchtraj.evaluation.testset import load_testset
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.store import MANIFEST, TrajectoryStore
from torchtraj.systems import DoubleIntegrator


@pytest.fixture(scope="module")
def trajs():
    solver = DirectCollocation(DoubleIntegrator(), method="radau", intervals=6, degree=3)
    return [solver.solve([1.0, 0.0]), solver.solve([0.3, -0.2]), solver.solve([9.0, 0.0])]


def _assert_identical(a, b):
    for f in dataclasses.fields(a):
        va, vb = getattr(a, f.name), getattr(b, f.name)
        if isinstance(va, np.ndarray):
            assert va.dtype == vb.dtype and np.array_equal(va, vb, equal_nan=True), f.name
        elif isinstance(va, dict) and f.name == "solver_state":
            assert va.keys() == vb.keys() and all(np.array_equal(va[k], vb[k]) for k in va)
        elif isinstance(va, float) and np.isnan(va):
            assert np.isnan(vb), f.name
        else:
            assert va == vb, f.name


def test_round_trip_is_exact(tmp_path, trajs):
    store = TrajectoryStore(tmp_path / "s", provenance={"system": "double_integrator", "seed": 3})
    for key, traj in zip(["b", "a", "c-failed"], trajs):
        store.write(key, traj, meta={"group": key})
    assert store.keys() == ["a", "b", "c-failed"] and len(store) == 3
    assert "a" in store and "zzz" not in store
    again = TrajectoryStore(tmp_path / "s")
    for key, traj in zip(["b", "a", "c-failed"], trajs):
        _assert_identical(again.read(key), traj)
        assert again.meta(key) == {"group": key}
    assert [t.cost for t in again.load_all()][:2] == [trajs[1].cost, trajs[0].cost]
    # the reread trajectory still interpolates and warm-starts
    np.testing.assert_array_equal(again.read("b").sample(40)[1], trajs[0].sample(40)[1])
    prov = again.provenance
    assert prov["system"] == "double_integrator" and prov["seed"] == 3
    assert {"torchtraj", "casadi", "numpy", "torch"} <= set(prov["versions"])
    assert not list((tmp_path / "s").glob("*.tmp"))  # no temporary files left behind


def test_overwrite_replaces_atomically(tmp_path, trajs):
    store = TrajectoryStore(tmp_path)
    store.write("k", trajs[0])
    store.write("k", trajs[1])
    _assert_identical(store.read("k"), trajs[1])
    manifest = json.loads((tmp_path / MANIFEST).read_text())
    assert list(manifest["entries"]) == ["k"] and manifest["entries"]["k"]["cost"] == trajs[1].cost


def test_truncated_and_corrupted_files_name_the_file(tmp_path, trajs):
    store = TrajectoryStore(tmp_path)
    path = store.write("a", trajs[0])
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=r"a\.npz"):
        store.read("a")
    path.write_bytes(data[:100] + bytes([data[100] ^ 0xFF]) + data[101:])
    with pytest.raises(StoreError, match=r"a\.npz.*checksum"):
        store.read("a")
    # without a manifest entry, the npz's own integrity checks still catch it (when the store opens)
    fresh = tmp_path / "fresh"
    TrajectoryStore(fresh)
    (fresh / "a.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(StoreError, match=r"a\.npz.*truncated or corrupted"):
        TrajectoryStore(fresh)
    with pytest.raises(StoreError, match="missing"):
        store.read("missing")


def test_corrupted_manifest_and_other_provenance_fail_clearly(tmp_path, trajs):
    TrajectoryStore(tmp_path / "p", provenance={"seed": 1}).write("a", trajs[0])
    with pytest.raises(StoreError, match=r"different provenance in \['seed'\]"):
        TrajectoryStore(tmp_path / "p", provenance={"seed": 2})
    TrajectoryStore(tmp_path / "p", provenance={"seed": 1})  # same provenance: fine
    (tmp_path / "p" / MANIFEST).write_text('{"format": "torchtraj-traj')
    with pytest.raises(StoreError, match=MANIFEST):
        TrajectoryStore(tmp_path / "p")


def test_bad_keys_are_rejected(tmp_path, trajs):
    store = TrajectoryStore(tmp_path)
    for key in ("", "../evil", "a/b", ".hidden"):
        with pytest.raises(ConfigError, match="invalid store key"):
            store.write(key, trajs[0])


def test_plot_of_a_trajectory_is_written(tmp_path, trajs):
    from torchtraj.ocp.plots import plot_trajectory

    fig = plot_trajectory(trajs[0], tmp_path / "traj.png", state_names=["p", "v"])
    assert (tmp_path / "traj.png").stat().st_size > 10_000
    assert len(fig.axes) == 3 and len(fig.axes[0].lines) == 4  # 2 curves + 2 grid markers


def test_control_spaced_samples_cluster_at_a_control_switch():
    """u steps from -1 to 1 within [0.5, 0.501] of t_f = 1: half the density sits in that cell."""
    from torchtraj.ocp.trajectory import Trajectory

    t = np.concatenate([np.linspace(0, 0.5, 51), np.linspace(0.501, 1.0, 50)])
    u = np.where(t <= 0.5, -1.0, 1.0)[:, None]
    x = np.stack([t, np.zeros_like(t)], 1)
    traj = Trajectory(t=t, x=x, u=u, costate=np.zeros_like(x), x_start=x[0], final_time=1.0, cost=1.0,
                      success=True, status="test", method="trapezoidal")
    ts, xs, us = traj.sample(41, spacing="control")
    assert ts[0] == 0.0 and ts[-1] == 1.0 and np.all(np.diff(ts) >= 0)
    near = np.sum(np.abs(ts - 0.5005) <= 0.001)
    assert 18 <= near <= 22  # half of the 41 points
    np.testing.assert_allclose(xs[:, 0], ts)  # states and controls at those times
    uniform, _, _ = traj.sample(41)
    np.testing.assert_allclose(uniform, np.linspace(0, 1, 41))
    with pytest.raises(ConfigError):
        traj.sample(41, spacing="switches")


# --- a store opened for reading (issue 30, item 5) -------------------------------------------
def _refuse_writes(*args, **kwargs):
    raise AssertionError("a store opened for reading was written")


@pytest.fixture
def read_only_testset(tmp_path, monkeypatch, trajs):
    """A two-trajectory store whose manifest lost one entry (a kill between the renames), on a
    read-only folder (chmod; root ignores it, so every write function of the store raises too)."""
    root = tmp_path / "set"
    store = TrajectoryStore(root)
    for key, traj in zip(("a", "b"), trajs[:2]):
        store.write(key, traj, meta={"group": "d0.1", "distance": 0.1})
    manifest = json.loads((root / MANIFEST).read_text())
    del manifest["entries"]["b"]
    (root / MANIFEST).write_text(json.dumps(manifest))
    before = snapshot(root)
    monkeypatch.setattr(store_module, "atomic_write_bytes", _refuse_writes)
    monkeypatch.setattr(store_module, "atomic_write_many", _refuse_writes)
    root.chmod(0o555)
    yield root, before
    root.chmod(0o755)


def test_a_read_only_store_is_read_without_a_repair(read_only_testset):
    root, before = read_only_testset
    if os.geteuid() != 0:  # chmod binds everyone but root
        assert not os.access(root, os.W_OK)
    cases = load_testset(root)
    assert [c.key for c in cases] == ["a", "b"] and {c.group for c in cases} == {"d0.1"}
    store = TrajectoryStore(root, read_only=True)
    assert store.keys() == ["a", "b"]  # the lost entry is rebuilt in memory, exactly, and not written
    with pytest.raises(StoreError, match="opened for reading only; cannot write 'c'"):
        store.write("c", store.read("a"))
    assert snapshot(root) == before


def test_reading_a_folder_that_is_no_store_creates_nothing(tmp_path):
    with pytest.raises(StoreError, match=r"not a trajectory store \(no manifest.json\); it is opened for reading"):
        TrajectoryStore(tmp_path / "none", read_only=True)
    assert not (tmp_path / "none").exists()
