"""Optimal-control benchmark on the Manutec r3 (issue 3).

Per transcription and grid: build time, and over ``x_0`` plus 20 random starts at
distances 0.05-0.3, the median cold and warm (from the ``x_0`` solution) solve time,
median IPOPT iterations, cost and final time at ``x_0``.  Baseline: the same
Hermite-Simpson problem written plainly with ``casadi.Opti`` (MX, no expansion, no
warm start), solved in the same process.  Last: wall time of generating the
300-trajectory test set serially and with the process pool.

    .venv/bin/python bench/ocp.py                 # everything (a few minutes on 2 cores)
    .venv/bin/python bench/ocp.py --skip-testset  # solver figures only
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from torchtraj.ocp import DirectCollocation
from torchtraj.ocp.testsets import generate_testset, sample_starts
from torchtraj.systems import ManutecR3

GRIDS = (("trapezoidal", 50, 3), ("trapezoidal", 100, 3), ("hermite_simpson", 25, 3),
         ("hermite_simpson", 50, 3), ("hermite_simpson", 100, 3), ("radau", 15, 3), ("radau", 25, 3),
         ("radau", 50, 3))


def starts(robot: ManutecR3, n: int = 20, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dist = rng.uniform(0.05, 0.3, n)
    return np.vstack([robot.x0, sample_starts(robot.x0, dist, robot.state_box, rng)])


def opti_baseline(robot: ManutecR3, intervals: int):
    """Hermite-Simpson with casadi.Opti and MX, as one would write it plainly; returns (opti, p, vars)."""
    problem = robot.point_to_point()
    f = robot.casadi_dynamics()
    N, T = intervals, 2 * intervals + 1
    opti = ca.Opti()
    X, U, tf = opti.variable(6, T), opti.variable(3, T), opti.variable()
    p = opti.parameter(6)
    h = tf / N
    F = [f(X[:, i], U[:, i]) for i in range(T)]
    cost = tf
    for k in range(N):
        a, m, e = 2 * k, 2 * k + 1, 2 * k + 2
        opti.subject_to(X[:, m] == (X[:, a] + X[:, e]) / 2 - h / 8 * (F[e] - F[a]))
        opti.subject_to(X[:, e] == X[:, a] + h / 6 * (F[a] + 4 * F[m] + F[e]))
        cost += 1e-3 * h / 6 * (ca.sumsqr(U[:, a]) + 4 * ca.sumsqr(U[:, m]) + ca.sumsqr(U[:, e]))
    opti.minimize(cost)
    lo, hi = problem.state_box.lower, problem.state_box.upper
    for i in range(1, T):
        opti.subject_to(opti.bounded(lo, X[:, i], hi))
    for i in range(T):
        opti.subject_to(opti.bounded(problem.control_box.lower, U[:, i], problem.control_box.upper))
    opti.subject_to(opti.bounded(problem.final_time_bounds[0], tf, problem.final_time_bounds[1]))
    opti.subject_to(X[:, 0] == p)
    opti.subject_to(X[:, -1] == problem.x_goal)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": 1e-8, "max_iter": 1000})
    return opti, p, (X, U, tf)


def bench_opti(robot, intervals, xs):
    t0 = time.perf_counter()
    opti, p, (X, U, tf) = opti_baseline(robot, intervals)
    build = time.perf_counter() - t0
    tau = np.linspace(0, 1, 2 * intervals + 1)
    times, iters, costs = [], [], []
    for x in xs:
        opti.set_value(p, x)
        opti.set_initial(X, (x[None] + tau[:, None] * (robot.x_goal - x)[None]).T)
        opti.set_initial(U, np.tile(robot.u_goal[:, None], (1, len(tau))))
        opti.set_initial(tf, 0.5)
        t0 = time.perf_counter()
        try:
            sol = opti.solve()
            stats, cost = sol.stats(), float(sol.value(opti.f))
        except RuntimeError:
            stats, cost = opti.stats(), float("nan")
        times.append(time.perf_counter() - t0)
        iters.append(stats["iter_count"])
        costs.append(cost)
    return build, np.median(times), np.median(iters), costs[0]


def bench_solver(robot, method, intervals, degree, xs):
    t0 = time.perf_counter()
    solver = DirectCollocation(robot, robot.point_to_point(), method=method, intervals=intervals, degree=degree)
    build = time.perf_counter() - t0
    cold = [solver.solve(x) for x in xs]
    warm = [solver.solve(x, warm_start=cold[0]) for x in xs[1:]]
    ok = sum(t.success for t in cold) + sum(t.success for t in warm)
    return {
        "build": build, "cold_s": np.median([t.wall_time for t in cold]),
        "cold_it": np.median([t.iterations for t in cold]), "warm_s": np.median([t.wall_time for t in warm]),
        "warm_it": np.median([t.iterations for t in warm]), "cost": cold[0].cost, "tf": cold[0].final_time,
        "ok": f"{ok}/{len(cold) + len(warm)}",
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-testset", action="store_true")
    parser.add_argument("--only-testset", action="store_true")
    parser.add_argument("--n-per-group", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    if not args.only_testset:
        solver_figures()
    if not args.skip_testset:
        testset_figures(args.n_per_group, args.workers)
    print(f"load average at end: {os.getloadavg()[0]:.2f}")


def solver_figures() -> None:
    robot = ManutecR3()
    xs = starts(robot)
    print(f"Manutec r3, x_0 + {len(xs) - 1} random starts at distance 0.05-0.3; casadi {ca.__version__}")
    print("| transcription | N | build s | cold median s | cold iters | warm median s | warm iters "
          "| cost at x_0 | t_f at x_0 | solved |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    ours = {}
    for method, intervals, degree in GRIDS:
        r = bench_solver(robot, method, intervals, degree, xs)
        ours[(method, intervals)] = r
        name = f"radau (d={degree})" if method == "radau" else method
        print(f"| {name} | {intervals} | {r['build']:.2f} | {r['cold_s']:.3f} | {r['cold_it']:.0f} | "
              f"{r['warm_s']:.3f} | {r['warm_it']:.0f} | {r['cost']:.7f} | {r['tf']:.6f} | {r['ok']} |", flush=True)
    print("\nBaseline: casadi.Opti + MX (no expansion, no warm start), Hermite-Simpson, same starts")
    print("| N | Opti build s | Opti cold median s | Opti iters | Opti cost at x_0 | ours cold s | "
          "speed-up cold | speed-up warm |")
    print("|---|---|---|---|---|---|---|---|")
    for intervals in (25, 50):
        build, med, it, cost = bench_opti(robot, intervals, xs)
        r = ours[("hermite_simpson", intervals)]
        print(f"| {intervals} | {build:.2f} | {med:.3f} | {it:.0f} | {cost:.7f} | {r['cold_s']:.3f} | "
              f"{med / r['cold_s']:.1f}x | {med / r['warm_s']:.1f}x |", flush=True)


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def testset_figures(n_per_group: int, workers: int) -> None:
    n = 6 * n_per_group
    print(f"\nTest set distance_groups ({n} trajectories, hermite_simpson N=50)")
    walls = {}
    with tempfile.TemporaryDirectory() as tmp:
        for executor, count in (("serial", None), ("process", workers)):
            t0, c0 = time.perf_counter(), _cpu_seconds()
            store = generate_testset("distance_groups", Path(tmp) / executor, n_per_group=n_per_group,
                                     executor=executor, workers=count, progress=False)
            walls[executor], cpu = time.perf_counter() - t0, _cpu_seconds() - c0
            trajs = store.load_all()
            failed = sum(not t.success for t in trajs)
            print(f"{executor:>8} (workers={count or 1}): {walls[executor]:.1f} s wall, {cpu:.1f} s CPU, "
                  f"{failed} failed, median cost {np.median([t.cost for t in trajs]):.5f}", flush=True)
        print(f"serial / parallel wall time = {walls['serial'] / walls['process']:.2f}")


if __name__ == "__main__":
    main()
