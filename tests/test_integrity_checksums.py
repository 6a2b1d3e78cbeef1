"""Checksums on everything a run stores, verified on load and on resume (issue 14, item 2)."""

import json
import shutil

import numpy as np
import pytest
import torch

import torchtraj
from approximators import Approximator, ExactGP
from torchtraj.errors import StoreError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.ocp.store import MANIFEST, TrajectoryStore
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

BUDGET = 2


def tiny_loop(run_dir, budget=BUDGET):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=30, warm_max_iter=10), [HaltonStrategy(mu=0.3)],
                        run_dir, solver=HermiteSimpson(intervals=12), budget=budget, progress=False, logger="none")


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    run = tmp_path_factory.mktemp("finished") / "run"
    tiny_loop(run).run()  # writes run.json too
    return run


@pytest.fixture
def run(finished, tmp_path):
    copy = tmp_path / "run"
    shutil.copytree(finished, copy)
    return copy


def _flip(path, seed, n=8):
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    start = int(rng.integers(0, len(data) - n))
    data[start:start + n] = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
    path.write_bytes(bytes(data))


def test_random_flips_in_approximator_files_never_load_as_another_policy(finished, tmp_path):
    original = Approximator.load(finished / "approximator.pt")
    x = torch.tensor([[0.3, -0.2], [1.0, 0.5], [-2.0, 0.1]], dtype=torch.float64)
    reference = original.predict_mean(x)
    refused = 0
    for seed in range(12):
        path = tmp_path / f"flip{seed}.pt"
        shutil.copy(finished / "approximator.pt", path)
        _flip(path, seed)
        try:
            loaded = Approximator.load(path)
        except StoreError as exc:
            assert path.name in str(exc)
            refused += 1
            continue
        assert torch.equal(loaded.predict_mean(x), reference), f"flip {seed} loaded as a different policy"
    assert refused >= 6  # nearly every byte of the file matters


def test_approximator_and_checkpoint_files_carry_their_checksums(run):
    for name in ("approximator.pt", "approximators/attempt_0001.pt", "checkpoint.pt"):
        state = torch.load(run / name, weights_only=True)
        assert len(state["sha256"]) == 64, name
    listed = torch.load(run / "checkpoint.pt", weights_only=True)["files"]
    assert sorted(listed) == ["approximator.pt", "approximators/attempt_0000.pt", "approximators/attempt_0001.pt"]


@pytest.mark.parametrize("name", ["checkpoint.pt", "approximators/attempt_0000.pt"])
def test_corrupted_or_missing_files_are_refused_on_resume_naming_them(run, name):
    _flip(run / name, 3, n=64)
    with pytest.raises(StoreError, match=name.split("/")[-1].replace(".", r"\.")):
        tiny_loop(run).run()
    (run / name).unlink()
    with pytest.raises(StoreError, match=name.split("/")[-1].replace(".", r"\.")):
        tiny_loop(run).run()


def test_a_damaged_latest_approximator_is_rebuilt_from_the_checkpoint_on_resume(run):
    before = Approximator.load(run / "approximator.pt")
    _flip(run / "approximator.pt", 5, n=64)
    with pytest.raises(StoreError, match=r"approximator\.pt"):
        torchtraj.load_policy(run)
    tiny_loop(run).run()
    after = Approximator.load(run / "approximator.pt")
    x = torch.tensor([[0.3, -0.2]], dtype=torch.float64)
    assert torch.equal(after.predict_mean(x), before.predict_mean(x))


def test_run_json_is_verified(run):
    info = json.loads((run / "run.json").read_text())
    assert len(info["sha256"]) == 64
    other = {"class_path": "torchtraj.systems.ManutecR3", "init_args": {}}
    (run / "run.json").write_text(json.dumps({**info, "system": other}))
    with pytest.raises(StoreError, match=r"run\.json: checksum mismatch"):
        torchtraj.load_policy(run)
    (run / "run.json").write_text(json.dumps(info)[:40])
    with pytest.raises(StoreError, match=r"run\.json: unreadable or truncated"):
        torchtraj.load_policy(run)
    (run / "run.json").write_text("{}")
    with pytest.raises(StoreError, match=r"run\.json: not a run record"):
        torchtraj.load_policy(run)


def test_deleted_manifest_or_trajectory_file_is_refused_on_resume(run):
    traj = run / "trajectories"
    (traj / "attempt_0001.npz").unlink()
    with pytest.raises(StoreError, match=r"missing.*attempt_0001\.npz"):
        tiny_loop(run).run()
    (traj / MANIFEST).unlink()
    with pytest.raises(StoreError, match=r"manifest\.json: missing"):
        tiny_loop(run).run()


def test_a_file_without_its_entry_is_rebuilt_exactly_when_intact_and_refused_otherwise(run):
    traj = run / "trajectories"
    manifest = json.loads((traj / MANIFEST).read_text())
    entry = manifest["entries"].pop("attempt_0001")
    (traj / MANIFEST).write_text(json.dumps(manifest))
    store = TrajectoryStore(traj)  # as a kill between the data file and the manifest leaves it
    assert store.keys() == ["attempt_0000", "attempt_0001"]
    assert json.loads((traj / MANIFEST).read_text())["entries"]["attempt_0001"] == entry
    assert store.meta("attempt_0001") == entry["meta"] and entry["meta"]["strategy"]
    # a damaged file without an entry cannot be verified: refused
    manifest["entries"].pop("attempt_0001", None)
    (traj / MANIFEST).write_text(json.dumps(manifest))
    _flip(traj / "attempt_0001.npz", 1, n=64)
    with pytest.raises(StoreError, match=r"attempt_0001\.npz.*no entry"):
        TrajectoryStore(traj)


def test_a_run_without_its_per_attempt_approximators_continues_exactly_once_told_to(run, tmp_path):
    """results/ keeps checkpoint.pt and approximator.pt, not approximators/: ``forget_history`` (and
    the ``forget_history`` subcommand) lets such a copy continue, with the same data and policy as
    the untouched run continued to the same budget."""
    from torchtraj.cli import main
    from torchtraj.learning import RunDirectory

    untouched = tmp_path / "untouched"
    shutil.copytree(run, untouched)
    shutil.rmtree(run / "approximators")
    with pytest.raises(StoreError, match=r"attempt_0000\.pt is missing.*forget_history"):
        tiny_loop(run, budget=BUDGET + 1).run()
    main(["forget_history", "--run_dir", str(run)])
    state = torch.load(run / "checkpoint.pt", weights_only=True)
    assert sorted(state["files"]) == ["approximator.pt"]
    assert state["forgotten"] == ["approximators/attempt_0000.pt", "approximators/attempt_0001.pt"]
    assert RunDirectory(run).forget_history() == []  # nothing more to forget: the checkpoint is unchanged
    assert torch.load(run / "checkpoint.pt", weights_only=True)["sha256"] == state["sha256"]
    with pytest.raises(StoreError, match=r"no approximator saved for attempt 1"):
        torchtraj.load_policy(run, attempt=1)

    continued, reference = tiny_loop(run, budget=BUDGET + 1).run(), tiny_loop(untouched, budget=BUDGET + 1).run()
    assert continued.successes == reference.successes == BUDGET + 1
    a, b = TrajectoryStore(run / "trajectories"), TrajectoryStore(untouched / "trajectories")
    assert a.keys() == b.keys() and len(a.keys()) == continued.attempts
    for key in a.keys():
        np.testing.assert_array_equal(a.read(key).x, b.read(key).x)
    x = torch.tensor([[0.3, -0.2], [1.0, 0.5]], dtype=torch.float64)
    assert torch.equal(torchtraj.load_policy(run).approximator.predict_mean(x),
                       torchtraj.load_policy(untouched).approximator.predict_mean(x))
    after = torch.load(run / "checkpoint.pt", weights_only=True)
    assert after["forgotten"] == state["forgotten"]  # the record survives the later iterations
    new = f"approximators/attempt_{continued.attempts - 1:04d}.pt"
    assert new in after["files"] and (run / new).is_file()  # later attempts have their files again


def test_forget_history_still_refuses_a_damaged_file_and_a_directory_without_checkpoint(run, tmp_path):
    from torchtraj.learning import RunDirectory

    (run / "approximators" / "attempt_0000.pt").unlink()
    _flip(run / "approximators" / "attempt_0001.pt", 2, n=64)
    with pytest.raises(StoreError, match=r"attempt_0001\.pt does not match the checksum"):
        RunDirectory(run).forget_history()
    with pytest.raises(StoreError, match=r"checkpoint\.pt: missing; there is no run history"):
        RunDirectory(tmp_path / "empty").forget_history()
