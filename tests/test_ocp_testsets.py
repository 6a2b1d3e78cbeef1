"""Test-set generation: seeded starts at the right distances, stored, resumable after interruption."""

import numpy as np
import pytest
import yaml

from torchtraj.box import Box
from torchtraj.errors import ConfigError
from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.ocp.testsets import DISTANCES, generate_testset, starts_for_testset
from torchtraj.systems import ManutecR3

TINY = dict(name="distance_groups", n_per_group=1, seed=5, system="double_integrator", method="trapezoidal",
            intervals=8, executor="serial", progress=False)


def test_distance_group_starts_are_seeded_and_exact():
    robot = ManutecR3()
    starts, dist, groups = starts_for_testset("distance_groups", robot.x0, robot.state_box, n_per_group=4, seed=0)
    assert starts.shape == (24, 6) and groups[:4] == ["d0.05"] * 4 and groups[-1] == "d0.3"
    np.testing.assert_allclose(np.linalg.norm(starts - robot.x0, axis=1), np.repeat(DISTANCES, 4), atol=1e-12)
    np.testing.assert_allclose(dist, np.repeat(DISTANCES, 4))
    again, _, _ = starts_for_testset("distance_groups", robot.x0, robot.state_box, n_per_group=4, seed=0)
    other, _, _ = starts_for_testset("distance_groups", robot.x0, robot.state_box, n_per_group=4, seed=1)
    np.testing.assert_array_equal(starts, again)
    assert not np.allclose(starts, other)
    # directions spread over all orthants: every component takes both signs
    signs = np.sign(starts - robot.x0)
    assert np.all((signs > 0).any(0)) and np.all((signs < 0).any(0))


def test_previous_work_starts_and_redraws_outside_the_box():
    robot = ManutecR3()
    starts, dist, _ = starts_for_testset("previous_work", robot.x0, robot.state_box, n_total=50, seed=2)
    assert starts.shape == (50, 6) and dist.min() >= 0.1 and dist.max() <= 0.3 and dist.std() > 0.03
    # a centre on the box's corner: only one orthant is inside, every start must be redrawn into it
    box = Box([0.0, 0.0], [1.0, 1.0])
    corner, _, _ = starts_for_testset("previous_work", np.zeros(2), box, n_total=30, seed=0)
    assert box.contains(corner).all()
    with pytest.raises(ConfigError, match="unknown test-set design"):
        starts_for_testset("random", robot.x0, robot.state_box)


def test_generation_stores_results_with_their_groups(tmp_path):
    store = generate_testset(out=tmp_path / "ts", **TINY)
    assert store.keys() == [f"distance_groups-{i:04d}" for i in range(6)]
    for key, dist in zip(store.keys(), DISTANCES):
        traj, meta = store.read(key), store.meta(key)
        assert traj.success, traj.status
        assert meta["distance"] == dist and meta["group"] == f"d{dist:g}"
        assert np.linalg.norm(traj.x_start - np.array([1.0, 0.0])) == pytest.approx(dist)
    assert store.provenance["seed"] == 5 and store.provenance["solver"]["method"] == "trapezoidal"


def test_interrupted_generation_resumes_where_it_stopped(tmp_path, monkeypatch):
    reference = generate_testset(out=tmp_path / "ref", **TINY)
    original_write = TrajectoryStore.write
    calls = {"write": 0, "solve": 0}

    def interrupting_write(self, key, traj, meta=None):
        if calls["write"] == 3:
            raise KeyboardInterrupt
        calls["write"] += 1
        return original_write(self, key, traj, meta)

    monkeypatch.setattr(TrajectoryStore, "write", interrupting_write)
    with pytest.raises(KeyboardInterrupt):
        generate_testset(out=tmp_path / "run", **TINY)
    monkeypatch.setattr(TrajectoryStore, "write", original_write)
    partial = TrajectoryStore(tmp_path / "run")
    assert len(partial) == 3 and not list((tmp_path / "run").glob("*.tmp"))

    original_solve = DirectCollocation.solve

    def counting_solve(self, *args, **kwargs):
        calls["solve"] += 1
        return original_solve(self, *args, **kwargs)

    monkeypatch.setattr(DirectCollocation, "solve", counting_solve)
    store = generate_testset(out=tmp_path / "run", **TINY)
    assert calls["solve"] == 3 and len(store) == 6
    for key in reference.keys():
        assert store.read(key).cost == pytest.approx(reference.read(key).cost, rel=1e-12)
    generate_testset(out=tmp_path / "run", **TINY)  # complete: nothing to do
    assert calls["solve"] == 3


def test_shipped_configs_match_the_generator_signature():
    import inspect
    from pathlib import Path

    params = set(inspect.signature(generate_testset).parameters)
    for name, size in (("distance_groups", 300), ("previous_work", 200)):
        config = yaml.safe_load((Path(__file__).parents[1] / "configs" / "testsets" / f"{name}.yaml").read_text())
        assert set(config) <= params and config["name"] == name and config["system"] == "manutec_r3"
        robot = ManutecR3()
        starts, _, _ = starts_for_testset(name, robot.x0, robot.state_box, config.get("n_per_group", 50),
                                      config.get("n_total", 200), config["seed"])
        assert len(starts) == size
