"""Exported policies (issue 27): every backend round-trips, the file runs with torch alone, bad files
and bad inputs fail clearly, the CLI writes it, and the Controller follows the evaluation's hand-over."""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import torchtraj
from approximators import DeepEnsemble, ExactGP, MCDropoutMLP
from torchtraj.box import Box
from torchtraj.errors import ExportError
from torchtraj.exported import (
    LEARNED,
    METADATA_NAME,
    PI,
    Controller,
    ExportedFileError,
    ExportedInputError,
    load_exported,
)
from torchtraj.policy import TrainedPolicy
from torchtraj.systems import DoubleIntegrator

ROOT = Path(__file__).resolve().parents[1]
BACKENDS = {
    "gp": lambda: ExactGP(max_iter=20),
    "mc_dropout": lambda: MCDropoutMLP(width=16, depth=2, max_epochs=60, lr=1e-2, num_samples=8, patience=0),
    "mc_dropout_fast": lambda: MCDropoutMLP(width=16, depth=2, max_epochs=60, lr=1e-2, num_samples=8, patience=0,
                                            fast_mean=True),
    "ensemble": lambda: DeepEnsemble(n_members=3, width=16, depth=2, max_epochs=60, lr=1e-2, patience=0),
}


def _training_data(n=150, seed=0):
    g = torch.Generator().manual_seed(seed)
    x = (torch.rand(n, 2, generator=g, dtype=torch.float64) * 2 - 1) * torch.tensor([4.0, 2.5], dtype=torch.float64)
    u = (-0.6 * x[:, :1] - 1.1 * x[:, 1:]).tanh() * 1.2  # saturates: the clipping matters
    return x, u


def _states(policy, n=10_000, seed=1):
    """``n`` states in and around the state box (the box widened by 50 %)."""
    box = policy.problem.state_box.widened(0.5)
    g = torch.Generator().manual_seed(seed)
    lo, hi = torch.as_tensor(box.lower), torch.as_tensor(box.upper)
    return lo + (hi - lo) * torch.rand((n, lo.shape[0]), generator=g, dtype=torch.float64)


@pytest.fixture(scope="module")
def policies():
    system = DoubleIntegrator()
    x, u = _training_data()
    out = {}
    for name, make in BACKENDS.items():
        approx = make()
        approx.fit(x, u)
        out[name] = TrainedPolicy(approx, system, system.point_to_point())
    return out


@pytest.fixture(scope="module")
def exported(policies, tmp_path_factory):
    folder = tmp_path_factory.mktemp("exported")
    return {name: policy.export(folder / f"{name}.pt2") for name, policy in policies.items()}


@pytest.mark.parametrize("name", list(BACKENDS))
def test_every_backend_round_trips_to_1e_12_on_10000_states(policies, exported, name):
    policy, law = policies[name], load_exported(exported[name])
    x = _states(policy)
    expected, got = policy(x), law(x)
    assert got.dtype == torch.float64 and got.shape == (10_000, 1)
    assert float((got - expected).abs().max()) <= 1e-12
    assert bool((expected.abs() == 1.0).any()), "some states saturate: the clipping is exercised"
    assert torch.equal(law(x[:1]), law(x[:1])) and law(x[:1]).shape == (1, 1)  # one state: the batch is dynamic
    assert float((law(x[:1]) - policy(x[:1])).abs().max()) <= 1e-12
    assert law(x.float()).dtype == torch.float32
    assert law(x[:0]).shape == (0, 1)
    record = law.metadata
    assert record["state_names"] == ["p", "v"] and record["control_names"] == ["a"]
    assert record["control_box"] == {"lower": [-1.0], "upper": [1.0]}
    assert record["backend"] == f"{type(policy.approximator).__module__}.{type(policy.approximator).__name__}"
    assert record["torchtraj_version"] == torchtraj.__version__ and "git_commit" in record
    assert record["handover"] is not None and record["handover"]["joint_indices"] == [0]


def test_the_fused_gp_export_agrees_with_the_library_to_its_tolerance(policies, tmp_path):
    from torchtraj.export_fused import FUSED_TOLERANCE

    policy = policies["gp"]
    law = load_exported(policy.export(tmp_path / "fused.pt2", fused=True))
    x = _states(policy)
    expected, got = policy(x), law(x)
    assert got.shape == (10_000, 1) and float((got - expected).abs().max()) <= FUSED_TOLERANCE
    assert bool((expected.abs() == 1.0).any()) and torch.equal(got.abs() == 1.0, expected.abs() == 1.0)
    assert float((law(x[:1]) - policy(x[:1])).abs().max()) <= FUSED_TOLERANCE
    record = law.metadata
    assert record["fused"] is True and record["library_agreement"]["tolerance"] == FUSED_TOLERANCE
    assert record["library_agreement"]["probes_max_difference"] <= FUSED_TOLERANCE
    # the file's program is the seven-operation law, not the library's replay
    n_calls = sum(1 for node in law.program.graph.nodes if node.op == "call_function")
    unfused = load_exported(policy.export(tmp_path / "unfused.pt2"))
    assert n_calls < sum(1 for node in unfused.program.graph.nodes if node.op == "call_function")
    assert unfused.metadata["fused"] is False


@pytest.mark.parametrize("name", ["mc_dropout", "ensemble", "matern"])
def test_the_fused_export_is_refused_for_another_backend_or_kernel(policies, tmp_path, name):
    system = DoubleIntegrator()
    if name == "matern":
        approx = ExactGP(max_iter=5, kernel="matern52")
        approx.fit(*_training_data())
        policy = TrainedPolicy(approx, system, system.point_to_point())
    else:
        policy = policies[name]
    with pytest.raises(ExportError, match="unfused"):
        policy.export(tmp_path / "p.pt2", fused=True)
    assert not (tmp_path / "p.pt2").exists()


def test_the_mc_dropout_export_is_what_predict_mean_computes(policies, exported):
    # the fixed-mask MC mean by default, the dropout-free network with fast_mean: different functions
    x = _states(policies["mc_dropout"], n=50)
    masked, fast = load_exported(exported["mc_dropout"]), load_exported(exported["mc_dropout_fast"])
    assert float((masked(x) - policies["mc_dropout"](x)).abs().max()) <= 1e-12
    assert float((fast(x) - policies["mc_dropout_fast"](x)).abs().max()) <= 1e-12
    assert float((masked(x) - fast(x)).abs().max()) > 1e-6


_BLOCKED = r"""
import importlib.abc, importlib.util, json, sys
import torch

BLOCKED = ("torchtraj", "approximators", "gpytorch", "casadi", "lightning")


class Blocker(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked in this process")
        return None


sys.meta_path.insert(0, Blocker())
for name in BLOCKED:
    try:
        __import__(name)
    except ImportError:
        pass
    else:
        raise SystemExit(f"{name} imported despite the blocker")
spec = importlib.util.spec_from_file_location("exported_copy", sys.argv[1])
module = importlib.util.module_from_spec(spec)
spec.loader.exec_module(module)
x = torch.load(sys.argv[3], weights_only=True)
law = module.load_exported(sys.argv[2])
controller = module.Controller.from_file(sys.argv[2])
controller.reset()
steps = [controller.step(row, 1e-3) for row in x[:20]]
torch.save({"u": law(x), "steps": torch.stack(steps)}, sys.argv[4])
loaded = sorted(m for m in sys.modules if m.split(".")[0] in BLOCKED)
print(json.dumps(loaded))
"""


def test_the_file_runs_where_torchtraj_gpytorch_casadi_and_lightning_cannot_be_imported(policies, exported,
                                                                                       tmp_path):
    name = "gp"
    x = _states(policies[name], n=10_000, seed=3)
    torch.save(x, tmp_path / "x.pt")
    script = tmp_path / "blocked.py"
    script.write_text(_BLOCKED)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    out = subprocess.run([sys.executable, str(script), str(ROOT / "torchtraj" / "exported.py"), str(exported[name]),
                          str(tmp_path / "x.pt"), str(tmp_path / "u.pt")], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []
    result = torch.load(tmp_path / "u.pt", weights_only=True)
    assert float((result["u"] - policies[name](x)).abs().max()) <= 1e-12
    library = policies[name].controller()
    library.reset()
    reference = torch.stack([library.step(row, 1e-3) for row in x[:20]])
    assert float((result["steps"] - reference).abs().max()) <= 1e-12


# --------------------------------------------------------------------------- bad files
def test_a_truncated_file_is_a_clear_error(exported, tmp_path):
    data = exported["ensemble"].read_bytes()
    for keep in (0, 100, len(data) // 2, len(data) - 10):
        path = tmp_path / f"cut{keep}.pt2"
        path.write_bytes(data[:keep])
        with pytest.raises(ExportedFileError, match=path.name):
            load_exported(path)
    with pytest.raises(ExportedFileError, match="no such export file"):
        load_exported(tmp_path / "missing.pt2")


def test_corrupted_bytes_never_load_as_another_policy(policies, exported, tmp_path):
    data = bytearray(exported["gp"].read_bytes())
    x = _states(policies["gp"], n=200)
    reference = load_exported(exported["gp"])(x)
    refused = 0
    rng = np.random.default_rng(0)
    for seed in range(16):
        corrupt = bytearray(data)
        start = int(rng.integers(0, len(corrupt) - 8))
        corrupt[start:start + 8] = rng.integers(0, 256, 8, dtype=np.uint8).tobytes()
        path = tmp_path / f"flip{seed}.pt2"
        path.write_bytes(bytes(corrupt))
        try:
            law = load_exported(path)
        except ExportedFileError as exc:
            assert path.name in str(exc)
            refused += 1
        else:  # the flip hit bytes nothing reads (padding, a name's case): the same law
            assert torch.equal(law(x), reference)
    assert refused >= 8


def _rewrite_record(src: Path, dst: Path, change) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith(METADATA_NAME):
                record = json.loads(data)
                change(record)
                data = json.dumps(record).encode()
            zout.writestr(item, data)


def test_a_record_that_disagrees_with_the_program_is_refused(exported, tmp_path):
    def shift_probe(record):
        record["probes"]["u"][0][0] += 1e-9

    def other_version(record):
        record["format_version"] = 99

    def other_weights(record):
        record["digest"] = "0" * 64

    for change, words in ((shift_probe, "recorded probes"), (other_version, "format version 99"),
                          (other_weights, "checksum")):
        path = tmp_path / f"{change.__name__}.pt2"
        _rewrite_record(exported["gp"], path, change)
        with pytest.raises(ExportedFileError, match=words):
            load_exported(path)
    other = tmp_path / "not_an_export.pt2"
    torch.save({"a": torch.zeros(2)}, other)
    with pytest.raises(ExportedFileError, match=other.name):
        load_exported(other)


# --------------------------------------------------------------------------- bad inputs
def test_a_state_of_the_wrong_width_names_the_expected_shape(exported):
    law = load_exported(exported["gp"])
    for bad in (torch.zeros(3, 3, dtype=torch.float64), torch.zeros(2, dtype=torch.float64), torch.zeros(1, 2, 1)):
        with pytest.raises(ExportedInputError, match=r"expected shape \(B, 2\) with columns \['p', 'v'\]"):
            law(bad)
    with pytest.raises(ExportedInputError, match="NaN"):
        law(torch.tensor([[float("nan"), 0.0]], dtype=torch.float64))
    controller = Controller.from_file(exported["gp"])
    with pytest.raises(ExportedInputError, match=r"expected shape \(2,\) or \(B, 2\)"):
        controller.step(torch.zeros(3, dtype=torch.float64), 1e-3)


def test_an_unbounded_control_box_an_untrained_approximator_and_an_existing_file_are_refused(policies, tmp_path):
    policy = policies["gp"]
    open_box = policy.problem.replace(control_box=Box([-np.inf], [1.0]))
    with pytest.raises(ExportError, match=r"unbounded in \['a'\]"):
        TrainedPolicy(policy.approximator, policy.system, open_box).export(tmp_path / "open.pt2")
    with pytest.raises(ExportError, match="not trained"):
        TrainedPolicy(ExactGP(), policy.system, policy.problem).export(tmp_path / "untrained.pt2")
    assert not (tmp_path / "open.pt2").exists() and not (tmp_path / "untrained.pt2").exists()
    path = policy.export(tmp_path / "p.pt2")
    with pytest.raises(ExportError, match="exists; pass overwrite=True"):
        policy.export(path)
    assert policy.export(path, overwrite=True) == path


# --------------------------------------------------------------------------- the command line
@pytest.fixture(scope="module")
def run(tmp_path_factory):
    from torchtraj.learning import HermiteSimpson, LearningLoop
    from torchtraj.strategies import HaltonStrategy

    run_dir = tmp_path_factory.mktemp("run") / "run"
    LearningLoop(DoubleIntegrator(), ExactGP(max_iter=30, warm_max_iter=10), [HaltonStrategy(mu=0.3)], run_dir,
                 solver=HermiteSimpson(intervals=12), budget=2, progress=False, logger="none").run()
    return run_dir


def test_the_export_subcommand_writes_the_run_s_policy(run, tmp_path, capsys):
    from torchtraj.cli import main

    out = tmp_path / "policy.pt2"
    main(["export", "--policy", str(run), "--out", str(out)])
    assert f"exported {run} to {out}" in capsys.readouterr().out
    law = load_exported(out)
    policy = torchtraj.load_policy(run)
    x = _states(policy)
    assert float((law(x) - policy(x)).abs().max()) <= 1e-12
    assert law.metadata["source"] == str(run)
    with pytest.raises(ExportError, match="exists; pass --overwrite"):
        main(["export", "--policy", str(run), "--out", str(out)])
    main(["export", "--policy", str(run), "--out", str(out), "--overwrite", "true", "--attempt", "0"])
    first = torchtraj.load_policy(run, 0)
    assert float((load_exported(out)(x) - first(x)).abs().max()) <= 1e-12
    main(["export", "--policy", str(run), "--out", str(out), "--overwrite", "true", "--fused", "true"])
    fused = load_exported(out)
    assert fused.metadata["fused"] is True and float((fused(x) - policy(x)).abs().max()) <= 1e-10


def test_a_run_without_a_trained_approximator_is_refused(run, tmp_path):
    import shutil

    from torchtraj.experiment import export_run

    bare = tmp_path / "bare"
    shutil.copytree(run, bare)
    (bare / "approximator.pt").unlink()
    with pytest.raises(ExportError, match="no trained approximator"):
        export_run(bare, tmp_path / "p.pt2")
    with pytest.raises(ExportError, match="not a torchtraj run directory"):
        export_run(tmp_path / "nothing", tmp_path / "p.pt2")
    assert not (tmp_path / "p.pt2").exists()


# --------------------------------------------------------------------------- the controller
def _library_steps(switched, xs, dt):
    """The evaluation's hand-over (SwitchedPolicy) stepped by hand: the simulator's transition rule
    at each sample (start: initial mode, one transition; later: a transition and, where the new
    mode's guard holds at once, one more), the control, then forward Euler on the integral."""
    modes, integrals, controls, failed_flags = [], [], [], []
    x0 = xs[0:1]
    mode, aux = switched.initial_mode(x0), switched.initial_aux(x0)
    t = torch.zeros(1, dtype=torch.float64)
    failed = torch.zeros(1, dtype=torch.bool)
    for k in range(xs.shape[0]):
        x = xs[k:k + 1]
        fired = switched.guard(t, x, aux, mode) >= 0
        if bool(fired.any()):
            aux, mode, f1 = switched.transition(t, x, aux, mode, fired)
            if k > 0:
                again = fired & (switched.guard(t, x, aux, mode) >= 0) & ~f1
                if bool(again.any()):
                    aux, mode, f2 = switched.transition(t, x, aux, mode, again)
                    f1 = f1 | (f2 & again)
            failed = failed | f1
        u = switched.control(t, x, aux, mode)
        aux = aux + dt * switched.aux_derivative(t, x, aux, mode)
        t = t + dt
        modes.append(int(mode[0]))
        integrals.append(aux[0].clone())  # after the step: what the next control uses
        controls.append(u[0].clone())
        failed_flags.append(bool(failed[0]))
    return modes, torch.stack(integrals), torch.stack(controls), failed_flags


def _approach_and_leave(n=60):
    """States from far away to the goal (entering ||p|| <= c_in), a dwell near it, then a jump away."""
    s = torch.linspace(0, 1, n, dtype=torch.float64)
    p = 1.5 * (1 - s) ** 2 - 0.01
    v = -3.0 * (1 - s) * 0.2
    xs = torch.stack([p, v], -1)
    jump = torch.tensor([[2.0, 1.0], [2.5, 1.0], [0.01, 0.0], [0.02, 0.01]], dtype=torch.float64)
    return torch.cat([xs, jump])


@pytest.mark.parametrize("on_exit", ["fail", "switch_back"])
@pytest.mark.parametrize("source", ["library", "file"])
def test_the_controller_follows_the_evaluation_s_hand_over_step_for_step(policies, tmp_path, on_exit, source):
    policy = policies["gp"]
    policy = TrainedPolicy(policy.approximator, policy.system, policy.problem, {"on_exit": on_exit})
    switched = policy.closed_loop(handover=True)
    xs, dt = _approach_and_leave(), 1e-3
    modes, integrals, controls, failed = _library_steps(switched, xs, dt)
    assert LEARNED in modes and PI in modes and modes[0] == LEARNED  # the sequence switches both ways
    controller = policy.controller() if source == "library" else Controller.from_file(policy.export(tmp_path / "c.pt2"))
    for _repeat in range(2):  # reset() starts a new run
        controller.reset()
        for k in range(xs.shape[0]):
            u = controller.step(xs[k], dt)
            assert int(controller.mode[0]) == modes[k], k
            assert float((controller.integral[0] - integrals[k]).abs().max()) <= 1e-15, k
            assert bool(controller.failed[0]) == failed[k], k
            assert float((u - controls[k]).abs().max()) <= 1e-12, k
    if on_exit == "fail":
        assert failed[-1]
    else:
        assert not any(failed) and modes.count(PI) < len(modes)


def test_a_controller_at_1khz_brings_the_double_integrator_to_its_goal(policies, exported):
    controller = Controller.from_file(exported["gp"])
    system = policies["gp"].system
    x, dt = torch.tensor([1.0, 0.0], dtype=torch.float64), 1e-3
    controller.reset()
    for _ in range(8000):  # 8 s, zero-order hold, RK4 substeps of the plant
        u = controller.step(x, dt).reshape(1, -1)
        xb = x.reshape(1, -1)
        k1 = system.dynamics(xb, u)
        k2 = system.dynamics(xb + 0.5 * dt * k1, u)
        k3 = system.dynamics(xb + 0.5 * dt * k2, u)
        k4 = system.dynamics(xb + dt * k3, u)
        x = (xb + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)).reshape(-1)
    assert controller.in_pi and not bool(controller.failed[0])
    assert float(x.norm()) < 0.05


# --------------------------------------------------------------------------- ONNX (optional extra)
def test_the_onnx_export_agrees_within_its_stated_tolerance(policies, tmp_path):
    onnx = pytest.importorskip("onnx")
    pytest.importorskip("onnxscript")
    ort = pytest.importorskip("onnxruntime")
    from torchtraj.export import ONNX_TOLERANCE, export_onnx

    for name in ("gp", "mc_dropout", "mc_dropout_fast", "ensemble"):
        path = export_onnx(policies[name], tmp_path / f"{name}.onnx")
        session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
        x = _states(policies[name], n=2000)
        (u,) = session.run(None, {"x": x.numpy()})
        assert u.dtype == np.float64 and u.shape == (2000, 1)
        assert float(np.abs(u - policies[name](x).numpy()).max()) <= ONNX_TOLERANCE, name
        (one,) = session.run(None, {"x": x[:1].numpy()})
        assert one.shape == (1, 1)
        record = json.loads({p.key: p.value for p in onnx.load(str(path)).metadata_props}["torchtraj_policy"])
        assert record["state_names"] == ["p", "v"] and record["n_u"] == 1
    with pytest.raises(ExportError, match="exists"):
        export_onnx(policies["gp"], tmp_path / "gp.onnx")


def test_the_exported_law_in_closed_loop_gives_the_library_s_per_start_outcomes(run, exported, tmp_path):
    # the evaluation's closed loop (dopri5, hand-over, box and goal events) from distance-group-like
    # starts, once with the library's mean and once with the exported file's
    from torchtraj.export_check import closed_loop_agreement
    from torchtraj.ocp.testsets import sample_starts

    policy = torchtraj.load_policy(run)
    problem = policy.problem
    distances = np.repeat([0.05, 0.1, 0.15, 0.2, 0.25, 0.3], 5)
    x0 = torch.as_tensor(sample_starts(problem.x_start, distances, problem.state_box, np.random.default_rng(0)))
    agreement = closed_loop_agreement(policy, policy.export(tmp_path / "p.pt2"), x0)
    assert agreement.same_events and len(agreement.library_events) == 30
    assert agreement.max_final_difference <= 1e-9 and agreement.max_time_difference <= 1e-9
    # a law that differs is caught: another policy of the same system (the module's MC-dropout
    # fit) flown in the file's place ends elsewhere
    other = closed_loop_agreement(policy, exported["mc_dropout"], x0, handover=False)
    assert other.max_final_difference > 1e-3


def test_the_closed_loop_script_flies_the_starts_of_a_store(run, capsys):
    # scripts/exported_closed_loop.py on the run's own trajectory store (a test set of two starts)
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "scripts" / "exported_closed_loop.py"
    spec = importlib.util.spec_from_file_location("exported_closed_loop", path)
    script = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(script)
    assert script.main(["--policy", str(run), "--testset", str(run / "trajectories")]) == 0
    assert "same event from 2 of 2" in capsys.readouterr().out
    assert script.main(["--policy", str(run), "--testset", str(run / "trajectories"), "--tol", "-1"]) == 1
