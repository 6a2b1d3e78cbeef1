"""Every speed target of issue 13 in one run, each as a ratio or a figure (same process).

    .venv/bin/python bench/targets.py              # GP prediction, dynamics, 300 rollouts, torchdiffeq
    .venv/bin/python bench/targets.py --loop       # plus the 30-trajectory Manutec r3 GP learning run
    .venv/bin/python bench/targets.py --device cuda  # the simulator and the GP on a GPU (where present)
    .venv/bin/python bench/targets.py --policy results/paper/full__gp__seed0/run   # a learned GP policy

Needs the ``bench`` extra (``pip install -e .[bench]``: torchdiffeq) for the baseline integrator.

1. GP mean vs the same-size dense computation (scaled ``cdist``, ``exp``, the product with
   ``alpha``), worst ratio over batches 1 ... 300 and 500 ... 2000 training points: target <= 2.
2. GP mean + exact variance vs the dense computation plus the triangular solve: target <= 3.
3. Manutec r3 dynamics at batch 300: the fused right-hand side vs the component-wise one, both without
   the input validation of ``dynamics`` (issue 13 asks for "well under" the old 430 us; the ratio is the
   robust figure).
4. 300 closed-loop rollouts of 3 t_f (3 x 0.5 s) under an exact-GP policy with 700 points (the PD-law
   policy of ``bench/simulate.py``, or with ``--policy RUN`` the GP a learning run ended with), DOPRI5 at
   rtol 1e-8, atol 1e-9, from the paper's distance groups around ``x_0``: target <= 5 s.
5. The same batch and policy through ``torchdiffeq.odeint`` (dopri5, same tolerances; one step size
   for the whole batch and its RMS norm over the batch): target ours / torchdiffeq <= 1.
6. With ``--loop``: the 30-trajectory learning run of the fast configuration
   (``configs/manutec_r3_fast.yaml``): target <= 30 s on the idle machine; and, as a figure only, the
   recommended configuration's 100-trajectory run (``configs/manutec_r3.yaml``: minutes).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the project root must shadow bench/approximators.py

from gp_predict import fitted_gp, measure  # noqa: E402
from simulate import distance_group_starts, fit_gp  # noqa: E402

from torchtraj.simulation import LearnedPolicy, simulate  # noqa: E402
from torchtraj.systems import ManutecR3  # noqa: E402
from torchtraj.systems.base import ControlSystem  # noqa: E402


def sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def best_time(fn, repeats: int, device: str = "cpu") -> float:
    """Best wall time of ``repeats`` calls; the CPU time of that call is kept in ``best_time.cpu``."""
    best, best_cpu = float("inf"), float("inf")
    for _ in range(repeats):
        sync(device)
        t, c = time.perf_counter(), time.process_time()
        fn()
        sync(device)
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        if wall < best:
            best, best_cpu = wall, cpu
    best_time.cpu = best_cpu
    return best


def gp_targets(sizes, batches) -> tuple[float, float]:
    worst_mean = worst_var = 0.0
    for n in sizes:
        gp = fitted_gp(n)
        for b in batches:
            r = measure(gp, b, repeats=5, inner=10)
            worst_mean, worst_var = max(worst_mean, r["mean_ratio"]), max(worst_var, r["var_ratio"])
            print(f"   N={gp.n_train:<5} batch={b:<4} mean/dense {r['mean_ratio']:.2f}  "
                  f"posterior/dense var {r['var_ratio']:.2f}  (mean {r['mean'] * 1e6:.0f} us)")
    return worst_mean, worst_var


def dynamics_target(device: str) -> tuple[float, float, float]:
    robot = ManutecR3()
    gen = torch.Generator().manual_seed(0)
    x = (torch.rand(300, 6, generator=gen, dtype=torch.float64) * 2 - 1).to(device)
    u = (torch.rand(300, 3, generator=gen, dtype=torch.float64) * 2 - 1).to(device)

    def many(fn, k=50):
        return lambda: [fn(x, u) for _ in range(k)]

    fused = comp = float("inf")
    with torch.no_grad():
        for _ in range(10):  # interleaved, so that a burst of load hits both alike
            fused = min(fused, best_time(many(robot._torch_dynamics), 1, device) / 50)
            comp = min(comp, best_time(many(lambda a, b: ControlSystem._torch_dynamics(robot, a, b)), 1, device) / 50)
    return fused, comp, comp / fused


def rollout_targets(device: str, n_train: int, horizon: float, repeats: int, run: str | None = None):
    system = ManutecR3()
    if run is None:
        gp = fit_gp(system, n_train, seed=0)
    else:
        from torchtraj import load_policy

        gp = load_policy(run).approximator
    x0 = torch.tensor(distance_group_starts(system, 50, seed=1)).to(device)
    if device != "cpu":
        gp.to(device)
    policy = LearnedPolicy(gp, system.control_box)
    simulate(system, policy, x0[:6], 0.05)  # warm-up
    res = None

    def ours():
        nonlocal res
        res = simulate(system, policy, x0, horizon, rtol=1e-8, atol=1e-9)

    t_ours = best_time(ours, repeats, device)
    cpu_ours = best_time.cpu
    t_diffeq, err = None, None
    try:
        from torchdiffeq import odeint
    except ImportError:
        print("   torchdiffeq is not installed (pip install -e .[bench]): no baseline")
    else:
        calls = [0]

        def f(_t, x):
            calls[0] += 1
            return system.dynamics(x, policy.control(_t, x, None, None))

        t_span = torch.tensor([0.0, horizon], dtype=x0.dtype, device=device)
        box_ok = [r == "horizon" for r in res.event]
        keep = torch.tensor(box_ok, device=device)
        out = {}

        def theirs():
            with torch.no_grad():
                out["x"] = odeint(f, x0, t_span, method="dopri5", rtol=1e-8, atol=1e-9)[-1]

        t_diffeq = best_time(theirs, repeats, device)
        err = float((out["x"][keep] - res.x_final[keep]).abs().max()) if bool(keep.any()) else float("nan")
        print(f"   torchdiffeq dopri5: {calls[0] // repeats} batched calls per run; ours {res.n_calls}")
    events = {e: res.event.count(e) for e in sorted(set(res.event))}
    return t_ours, cpu_ours, t_diffeq, err, events, gp.n_train


def loop_target(config: str) -> float:
    cmd = [sys.executable, str(ROOT / "bench" / "loop.py"), "--config", config]
    start = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, env=os.environ | {"PYTHONPATH": str(ROOT)})
    wall = time.perf_counter() - start
    for line in out.stdout.splitlines():
        if line.startswith(("iterations", "fitting", "strategies", "solving", "wall time")):
            print("   " + line)
    return wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--gp-sizes", type=int, nargs="+", default=[500, 1000, 2000])
    parser.add_argument("--gp-batches", type=int, nargs="+", default=[1, 10, 100, 300])
    parser.add_argument("--n-train", type=int, default=700)
    parser.add_argument("--policy", default=None, help="a Manutec r3 GP run directory: roll out its learned policy")
    parser.add_argument("--horizon", type=float, default=1.5, help="3 t_f with t_f about 0.5 s")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--loop", action="store_true", help="also the 30-trajectory learning runs (minutes)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    load = os.getloadavg()
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, device={args.device}, "
          f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    results = []
    print("1-2. exact-GP prediction vs the dense reference (CPU):")
    worst_mean, worst_var = gp_targets(args.gp_sizes, args.gp_batches)
    results += [("GP mean / dense reference (worst)", f"{worst_mean:.2f}", "<= 2", worst_mean <= 2),
                ("GP posterior / dense + triangular solve (worst)", f"{worst_var:.2f}", "<= 3", worst_var <= 3)]
    print("3. Manutec r3 dynamics, batch 300:")
    fused, comp, ratio = dynamics_target(args.device)
    print(f"   fused {fused * 1e6:.0f} us, component-wise {comp * 1e6:.0f} us")
    results.append(("dynamics batch 300: component-wise / fused", f"{ratio:.2f} ({fused * 1e6:.0f} us)",
                    "well under 430 us", None))
    what = f"learned GP policy of {args.policy}" if args.policy else f"PD-law GP policy with {args.n_train} points"
    print(f"4-5. 300 rollouts of {args.horizon:g} s, {what}:")
    t_ours, cpu_ours, t_diffeq, err, events, n_gp = rollout_targets(args.device, args.n_train, args.horizon,
                                                                    args.repeats, args.policy)
    print(f"   ours {t_ours:.2f} s wall, {cpu_ours:.2f} s CPU (one thread: the idle-machine wall time), "
          f"events {events}")
    results.append((f"300 rollouts, GP {n_gp} points, wall [s]", f"{t_ours:.2f}", "<= 5", t_ours <= 5))
    results.append((f"300 rollouts, GP {n_gp} points, CPU [s]", f"{cpu_ours:.2f}", "<= 5", cpu_ours <= 5))
    if t_diffeq is not None:
        print(f"   torchdiffeq {t_diffeq:.2f} s; max |x_final - ours| over rows that ran to the horizon {err:.1e}")
        results.append(("simulator / torchdiffeq dopri5", f"{t_ours / t_diffeq:.2f}", "<= 1", t_ours <= t_diffeq))
    if args.loop:
        print("6. Manutec r3 learning runs (bench/loop.py, own process):")
        print("   configs/manutec_r3_fast.yaml (30 trajectories):")
        wall = loop_target("configs/manutec_r3_fast.yaml")
        results.append(("30-trajectory run, manutec_r3_fast [s]", f"{wall:.1f}", "<= 30 (idle)", wall <= 30))
        print("   configs/manutec_r3.yaml (100 trajectories):")
        wall = loop_target("configs/manutec_r3.yaml")
        results.append(("100-trajectory run, manutec_r3 [s]", f"{wall:.1f}", "-", None))
    print()
    print(f"{'target':<52}{'figure':>18}{'goal':>20}  met")
    for name, figure, goal, met in results:
        print(f"{name:<52}{figure:>18}{goal:>20}  {'-' if met is None else ('yes' if met else 'NO')}")
    print(f"load average at the end: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")


if __name__ == "__main__":
    main()
