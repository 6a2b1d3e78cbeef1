"""Latency of a learned policy: library versus exported file (versus ONNX), and the OCP solve it replaces.

For each run directory: evaluation at one state and at a batch of 32 on one thread, p50 / p99 /
max over ``--calls`` calls after ``--warmup`` calls, of

- ``library``: ``torchtraj.load_policy(run)(x)`` (validation, the approximator's mean, clipping);
- ``exported``: ``torchtraj.exported.load_exported(file)(x)`` (input checks, the traced program);
- ``exported fused``: the same for ``export(..., fused=True)`` (RBF exact GPs only: the law in seven
  operations, :mod:`torchtraj.export_fused`);
- ``controller``: ``Controller.step(x, dt)`` of the exported file (one state; hand-over included);
- ``onnx``: an ONNX Runtime session on one thread (with the ``onnx`` extra installed);

and in the same process one warm-started OCP solve of the run's problem (its transcription from
``run.json``; warm-started from the solution at the problem's start, solved from a start 0.1 away)
as the figure the policy replaces.  Without a run directory a small double-integrator GP run is
trained first (about a minute).

    .venv/bin/python bench/latency.py RUN [RUN ...]      # e.g. a Manutec r3 GP run
    .venv/bin/python bench/latency.py --calls 20000 --no-ocp RUN
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def timings(fn, x, calls: int, warmup: int) -> dict:
    """p50 / p99 / max in microseconds of ``fn(x)`` over ``calls`` calls after ``warmup``."""
    for _ in range(warmup):
        fn(x)
    clock = time.perf_counter_ns
    samples = np.empty(calls)
    for i in range(calls):
        t0 = clock()
        fn(x)
        samples[i] = clock() - t0
    samples /= 1e3
    return {"p50": float(np.percentile(samples, 50)), "p99": float(np.percentile(samples, 99)),
            "max": float(samples.max())}


def small_run(folder: Path) -> Path:
    """A double-integrator GP run of 4 trajectories (the tests' size)."""
    from approximators import ExactGP
    from torchtraj.learning import HermiteSimpson, LearningLoop
    from torchtraj.strategies import HaltonStrategy
    from torchtraj.systems import DoubleIntegrator

    run = folder / "double_integrator_gp"
    LearningLoop(DoubleIntegrator(), ExactGP(max_iter=40), [HaltonStrategy(mu=0.3)], run,
                 solver=HermiteSimpson(intervals=20), budget=4, progress=False, logger="none").run()
    return run


def ocp_solve(run: Path, policy) -> dict:
    """One cold solve at the problem's start and one warm-started solve from a start 0.1 away."""
    from torchtraj.ocp import DirectCollocation
    from torchtraj.run import RunDirectory

    solver = (RunDirectory(run).read_info().solver or {}).get("init_args", {})
    settings = {k: solver[k] for k in ("method", "intervals", "degree") if k in solver}
    ocp = DirectCollocation(policy.system, policy.problem, **settings)
    x0 = np.asarray(policy.problem.x_start, dtype=np.float64)
    t0 = time.perf_counter()
    cold = ocp.solve(x0)
    cold_s = time.perf_counter() - t0
    direction = np.random.default_rng(0).normal(size=x0.shape)
    start = policy.problem.state_box.clip(x0 + 0.1 * direction / np.linalg.norm(direction))
    t0 = time.perf_counter()
    warm = ocp.solve(start, warm_start=cold)
    warm_s = time.perf_counter() - t0
    return {"settings": settings, "cold_s": cold_s, "cold_success": bool(cold.success), "warm_s": warm_s,
            "warm_success": bool(warm.success), "warm_iterations": getattr(warm, "iterations", None)}


def bench_run(run: Path, folder: Path, calls: int, warmup: int, ocp: bool) -> list[dict]:
    import torchtraj
    from torchtraj.errors import ExportError
    from torchtraj.exported import Controller, load_exported

    policy = torchtraj.load_policy(run)
    name = f"{run.name} ({type(policy.approximator).__name__}, {policy.approximator.n_train} points)"
    path = policy.export(folder / f"{run.name}.pt2", overwrite=True)
    law = load_exported(path)
    box = policy.problem.state_box
    gen = torch.Generator().manual_seed(0)
    lo, hi = torch.as_tensor(box.lower), torch.as_tensor(box.upper)
    batch = lo + (hi - lo) * torch.rand((32, lo.shape[0]), generator=gen, dtype=torch.float64)
    one = batch[:1].clone()
    rows = []
    candidates = [("library", policy), ("exported", law)]
    try:
        candidates.append(("exported fused", load_exported(policy.export(folder / f"{run.name}_fused.pt2",
                                                                           overwrite=True, fused=True))))
    except ExportError as exc:
        print(f"({name}: no fused export: {exc})")
    try:
        import onnxruntime as ort

        from torchtraj.export import export_onnx

        onnx_path = export_onnx(policy, folder / f"{run.name}.onnx", overwrite=True)
        options = ort.SessionOptions()
        options.intra_op_num_threads = options.inter_op_num_threads = 1
        session = ort.InferenceSession(str(onnx_path), options, providers=["CPUExecutionProvider"])
        candidates.append(("onnx", lambda x: session.run(None, {"x": x})[0]))
    except ImportError:
        print("(onnx extra not installed: no ONNX figures)")
    for label, fn in candidates:
        for size, x in (("1", one), ("32", batch)):
            arg = x.numpy() if label == "onnx" else x
            rows.append({"run": name, "what": label, "batch": size, **timings(fn, arg, calls, warmup)})
    controller = Controller.from_file(path)
    controller.reset()
    state = one[0].clone()
    rows.append({"run": name, "what": "controller.step", "batch": "1",
                 **timings(lambda x: controller.step(x, 1e-3), state, calls, warmup)})
    if ocp:
        solve = ocp_solve(run, policy)
        rows.append({"run": name, "what": f"OCP warm solve {solve['settings']} (success={solve['warm_success']}; "
                                          f"cold {solve['cold_s'] * 1e3:.0f} ms)",
                     "batch": "1", "p50": solve["warm_s"] * 1e6, "p99": float("nan"), "max": float("nan")})
    return rows


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="*", type=Path, help="run directories (default: train a small one)")
    parser.add_argument("--calls", type=int, default=10_000)
    parser.add_argument("--warmup", type=int, default=1_000)
    parser.add_argument("--no-ocp", action="store_true", help="skip the OCP solve")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} thread; load average "
          f"{' '.join(f'{v:.2f}' for v in os.getloadavg())} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        runs = args.runs or [small_run(folder)]
        rows = []
        for run in runs:
            rows += bench_run(run, folder, args.calls, args.warmup, not args.no_ocp)
    print("\n| run | evaluation | batch | p50 (us) | p99 (us) | max (us) |\n| --- | --- | --- | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['run']} | {r['what']} | {r['batch']} | {r['p50']:.1f} | {r['p99']:.1f} | {r['max']:.1f} |")
    for run_name in dict.fromkeys(r["run"] for r in rows):
        mine = {(r["what"], r["batch"]): r for r in rows if r["run"] == run_name}
        ocp = [r for r in rows if r["run"] == run_name and r["what"].startswith("OCP")]
        for what in ("exported", "exported fused"):
            if ocp and (what, "1") in mine:
                ratio = ocp[0]["p50"] / mine[(what, "1")]["p50"]
                print(f"{run_name}: the warm OCP solve takes {ratio:,.0f}x the {what} one-state median")
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
