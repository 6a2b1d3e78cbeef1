"""Run an exported policy's Controller in a fixed-rate loop against the simulated Manutec r3 arm.

The loop is paced by the wall clock (``--rate`` Hz, default 1 kHz): at each tick the controller
computes ``u = controller.step(x, dt)`` from the measured state, the plant (the arm's CasADi
dynamics, one RK4 step of ``dt`` with ``u`` held, one compiled CasADi call) advances, and the
loop waits for the next tick (ticks it fell behind are dropped and counted, as a real-time loop
would).  Reported: the controller's compute time, the tick jitter (how late each tick started),
ticks that overran their period, when the hand-over to the PI controller happened and the final
distance to the goal.

    .venv/bin/python scripts/control_loop.py --policy policy.pt2          # an export file
    .venv/bin/python scripts/control_loop.py --policy runs/manutec_r3_gp  # a run (exported first)
    .venv/bin/python scripts/control_loop.py                               # trains a tiny arm run first

Keep ``--seconds`` short on a shared machine: the loop spins on its core while it waits.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def tiny_arm_run(folder: Path) -> Path:
    """A Manutec r3 GP run of 3 trajectories on a coarse grid (a rough policy; a minute or two)."""
    from approximators import ExactGP
    from torchtraj.learning import HermiteSimpson, LearningLoop
    from torchtraj.strategies import HaltonStrategy
    from torchtraj.systems import ManutecR3

    run = folder / "manutec_r3_tiny"
    LearningLoop(ManutecR3(), ExactGP(max_iter=30), [HaltonStrategy(mu=0.1)], run,
                 solver=HermiteSimpson(intervals=20), budget=3, progress=False, logger="none").run()
    return run


def percentiles(values_us: np.ndarray) -> str:
    return (f"p50 {np.percentile(values_us, 50):7.1f} us  p99 {np.percentile(values_us, 99):7.1f} us  "
            f"max {values_us.max():7.1f} us")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, help="an export file (.pt2) or a run directory of the Manutec r3")
    parser.add_argument("--rate", type=float, default=1000.0, help="control rate in Hz")
    parser.add_argument("--seconds", type=float, default=2.0, help="length of the run (wall clock)")
    parser.add_argument("--start-distance", type=float, default=0.1, help="distance of the start from x_start")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)

    from torchtraj.exported import Controller

    with tempfile.TemporaryDirectory() as tmp:
        source = args.policy
        if source is None:
            print("no --policy: training a tiny Manutec r3 run first ...")
            source = tiny_arm_run(Path(tmp))
        if source.is_dir():
            import torchtraj

            source = torchtraj.load_policy(source).export(Path(tmp) / "policy.pt2")
        controller = Controller.from_file(source)
    record = controller.law.metadata
    from torchtraj.systems import as_system

    system = as_system({"class_path": record["system"], "init_args": record.get("system_config") or {}})
    f = system.casadi_dynamics()
    problem = system.point_to_point()
    direction = np.random.default_rng(0).normal(size=system.n_x)
    x = problem.state_box.clip(problem.x_start + args.start_distance * direction / np.linalg.norm(direction))
    goal = np.nan_to_num(problem.x_goal)

    import casadi as ca

    dt = 1.0 / args.rate
    xs, us = ca.SX.sym("x", system.n_x), ca.SX.sym("u", system.n_u)
    k1 = f(xs, us)
    k2 = f(xs + 0.5 * dt * k1, us)
    k3 = f(xs + 0.5 * dt * k2, us)
    k4 = f(xs + dt * k3, us)
    rk4 = ca.Function("rk4", [xs, us], [xs + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])  # u held over dt

    def plant(x, u):
        return np.asarray(rk4(x, u)).ravel()

    n = int(round(args.seconds * args.rate))
    compute, late = np.empty(n), np.empty(n)
    switch_tick, overruns, missed = None, 0, 0
    controller.reset()
    clock = time.perf_counter
    tick = clock() + 0.01
    for k in range(n):
        while (now := clock()) < tick:
            if tick - now > 5e-4:
                time.sleep(1e-4)
        late[k] = now - tick
        u = controller.step(torch.from_numpy(x), dt)
        compute[k] = clock() - now
        x = plant(x, u.numpy())
        if switch_tick is None and controller.in_pi:
            switch_tick = k
        if clock() - now > dt:
            overruns += 1
        tick += dt
        behind = int((clock() - tick) // dt)  # a real-time loop drops the ticks it missed
        if behind > 0:
            missed += behind
            tick += behind * dt
    print(f"{record['backend']} on {record['system']}: {n} ticks at {args.rate:g} Hz "
          f"(load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores)")
    print(f"controller.step: {percentiles(compute * 1e6)}")
    print(f"tick jitter:     {percentiles(late * 1e6)}  ({overruns} ticks overran {dt * 1e6:.0f} us with the "
          f"plant, {missed} ticks dropped)")
    print(f"hand-over to PI: {'never' if switch_tick is None else f'at t = {switch_tick * dt:.3f} s'}; "
          f"failed: {bool(controller.failed[0])}; final distance to the goal {np.linalg.norm(x - goal):.4f}")


if __name__ == "__main__":
    main()
