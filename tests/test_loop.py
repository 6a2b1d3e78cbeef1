"""The learning loop: a tiny end-to-end run, failed solves, run directory, resuming after SIGKILL."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch

import torchtraj
from approximators import Approximator, ExactGP
from torchtraj.errors import ConfigError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.learning.context import StrategySimulation, make_rollout
from torchtraj.ocp.store import TrajectoryStore
from torchtraj.strategies import AdjointStrategy, FixedStarts, HaltonStrategy, SimulationStrategy, StrategyContext
from torchtraj.systems import DoubleIntegrator

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "double_integrator_gp.yaml"


def tiny_loop(run_dir, strategies, budget=3, **kw):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=40, warm_max_iter=15), strategies, run_dir,
                        solver=HermiteSimpson(intervals=15), budget=budget, progress=False, logger="none", **kw)


def test_failed_solve_is_logged_adds_no_data_and_the_loop_moves_on(tmp_path):
    # (4.9, 3.0) cannot stop inside |p| <= 5 with |a| <= 1: the OCP is infeasible
    strategies = [FixedStarts(starts=[[4.9, 3.0]]), HaltonStrategy(mu=0.3)]
    result = tiny_loop(tmp_path / "run", strategies, budget=2).run()
    assert result.successes == 2 and result.attempts == 3
    first, failed, third = result.records
    assert first["strategy"] == "initial" and first["success"] == 1
    assert failed["strategy"] == "fixed" and failed["success"] == 0 and failed["offered"] == 0
    assert failed["n_train"] == first["n_train"]  # no data from a failed solve
    assert third["strategy"] == "halton" and third["success"] == 1
    store = TrajectoryStore(tmp_path / "run" / "trajectories")
    assert store.keys() == ["attempt_0000", "attempt_0001", "attempt_0002"]
    assert not store.read("attempt_0001").success
    with open(tmp_path / "run" / "log.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["attempt"] for r in rows] == ["0", "1", "2"] and rows[1]["status"] == failed["status"]


def test_run_directory_holds_everything_and_the_policy_loads(tmp_path):
    run = tmp_path / "run"
    loop = tiny_loop(run, [AdjointStrategy(), SimulationStrategy(), HaltonStrategy()], budget=3)
    result = loop.run()  # a run started from Python writes its run.json itself
    assert result.successes == 3
    for name in ("checkpoint.pt", "approximator.pt", "log.csv", "run.json", "trajectories/manifest.json"):
        assert (run / name).exists(), name
    assert sorted(p.name for p in (run / "approximators").iterdir()) == [f"attempt_{i:04d}.pt" for i in range(3)]
    policy = torchtraj.load_policy(run)
    x = torch.tensor([[1.0, 0.0], [0.2, -0.1]], dtype=torch.float64)
    u = policy(x)
    assert u.shape == (2, 1) and bool((u.abs() <= 1.0).all())
    torch.testing.assert_close(u, Approximator.load(run / "approximator.pt").predict_mean(x).clamp(-1, 1))
    # which strategy proposed which start: the double integrator's co-state norm has no interior peak
    # (no adjoint candidate); the simulation strategy's candidate comes from the first trajectory and
    # the approximator fitted on it; then Halton's first point x0 + 0.3 (0, -1)
    assert [r["strategy"] for r in result.records] == ["initial", "simulation", "halton"]
    starts = [np.array(json.loads(r["x_start"])) for r in result.records]
    first = TrajectoryStore(run / "trajectories").read("attempt_0000")
    fitted = Approximator.load(run / "approximators" / "attempt_0000.pt")
    problem = loop.problem
    ctx = StrategyContext(problem.x_start, problem.state_box, fitted, problem.x_goal,
                          rollout=make_rollout(loop.system, fitted, problem.control_box, StrategySimulation()))
    (expected, _), = SimulationStrategy().raw_candidates(first, ctx)
    np.testing.assert_allclose(starts[1], expected, atol=1e-9)
    np.testing.assert_allclose(starts[2], [1.0, -0.3], atol=1e-12)
    # the policy on optimal trajectories it was not trained on (measured mean errors 0.034 and 0.042)
    solver = HermiteSimpson(intervals=15).build(loop.system, problem)
    for x_start in ([1.1, -0.1], [0.9, -0.2]):
        traj = solver.solve(np.array(x_start))
        _, xs, us = traj.sample(33)
        err = (policy(torch.as_tensor(xs)) - torch.as_tensor(us)).abs().mean()
        assert traj.success and float(err) < 0.1, (x_start, float(err))
    # resuming with other settings is refused; a larger budget continues the run
    with pytest.raises(ConfigError, match="other settings"):
        tiny_loop(run, [HaltonStrategy()], budget=4).run()
    more = tiny_loop(run, [AdjointStrategy(), SimulationStrategy(), HaltonStrategy()], budget=4).run()
    assert more.successes == 4 and len(more.records) == 4


def test_a_resume_keeps_the_run_s_provenance_and_records_itself(tmp_path, monkeypatch):
    # run.json says where a run came from; continuing it at another commit appends, never rewrites
    import torchtraj.provenance as prov

    run = tmp_path / "run"
    monkeypatch.setattr(prov, "git_commit", lambda path=None: "aaaa")
    tiny_loop(run, [HaltonStrategy(mu=0.3)], budget=1).run()
    first = json.loads((run / "run.json").read_text())
    assert first["provenance"]["commit"] == "aaaa" and "resumes" not in first["provenance"]
    monkeypatch.setattr(prov, "git_commit", lambda path=None: "bbbb+dirty")
    tiny_loop(run, [HaltonStrategy(mu=0.3)], budget=2).run()
    second = json.loads((run / "run.json").read_text())
    assert second["provenance"]["commit"] == "aaaa" and second["versions"] == first["versions"]
    assert [r["commit"] for r in second["provenance"]["resumes"]] == ["bbbb+dirty"]
    torchtraj.load_policy(run)  # the rewritten record keeps a valid checksum


def _fit_command(run_dir, budget):
    return [sys.executable, "-m", "torchtraj.cli", "fit", "--config", str(CONFIG), "--run.run_dir",
            str(run_dir), "--run.progress", "false", "--run.logger", "none", "--budget", str(budget)]


def _dataset(run_dir):
    state = torch.load(run_dir / "approximator.pt", weights_only=False)
    store = TrajectoryStore(run_dir / "trajectories")
    return state["x_train"], state["u_train"], {k: store.read(k) for k in store.keys()}


def test_killed_run_resumes_to_the_same_dataset(tmp_path):
    budget = 5
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    reference = tmp_path / "uninterrupted"
    subprocess.run(_fit_command(reference, budget), check=True, env=env, capture_output=True, timeout=600)

    resumed = tmp_path / "killed"
    proc = subprocess.Popen(_fit_command(resumed, budget), env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    while time.time() < deadline and len(list((resumed / "trajectories").glob("*.npz"))) < 2:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert len(list((resumed / "trajectories").glob("*.npz"))) < budget  # it really was interrupted
    subprocess.run(_fit_command(resumed, budget), check=True, env=env, capture_output=True, timeout=600)

    x_ref, u_ref, trajs_ref = _dataset(reference)
    x_res, u_res, trajs_res = _dataset(resumed)
    assert list(trajs_res) == list(trajs_ref) == [f"attempt_{i:04d}" for i in range(budget)]
    for key in trajs_ref:
        np.testing.assert_array_equal(trajs_res[key].x, trajs_ref[key].x)
    torch.testing.assert_close(x_res, x_ref, rtol=0, atol=0)
    torch.testing.assert_close(u_res, u_ref, rtol=0, atol=0)
    with open(resumed / "log.csv") as fh:
        attempts = [int(r["attempt"]) for r in csv.DictReader(fh)]
    assert attempts == list(range(budget))
