"""Time per batched torch dynamics evaluation (batch 1, 300, 30000) and per CasADi call.

    .venv/bin/python bench/dynamics.py
    .venv/bin/python bench/dynamics.py --compile     # also torch.compile of both formulations (slow to compile)

Rows: ``dynamics`` (the public call: validation plus the Manutec r3's fused formulation,
``ManutecR3._torch_dynamics``); ``component-wise`` (the generic ``rhs`` evaluated component by
component in torch, what ``dynamics`` did before; about 150 kernels); with ``--compile`` the two
right-hand sides under ``torch.compile(dynamic=True)`` (inductor, C++ on the CPU), with the
first-call compile time.  The ratio column is component-wise / fused in the same process.
"""

from __future__ import annotations

import argparse
import sys
import time
import timeit
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchtraj.systems import ManutecR3  # noqa: E402
from torchtraj.systems.base import ControlSystem  # noqa: E402


def per_call(fn, min_time: float = 0.5) -> float:
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    number = max(number, int(number * min_time / 0.2))
    return min(timer.repeat(repeat=5, number=number)) / number


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--compile", action="store_true", help="also time torch.compile of both formulations")
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 300, 30000])
    args = parser.parse_args()
    torch.set_num_threads(1)
    robot = ManutecR3()
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, float64")
    print(f"{'what':<36}{'per call':>14}{'per state':>14}{'comp/fused':>12}")

    def component_wise(x, u):
        return ControlSystem._torch_dynamics(robot, x, u)

    compiled = {}
    if args.compile:
        for name, fn in (("fused", robot._torch_dynamics), ("component-wise", component_wise)):
            compiled[name] = torch.compile(fn, dynamic=True)
    for batch in args.batches:
        x = torch.tensor(rng.uniform(-1, 1, (batch, 6)))
        u = torch.tensor(rng.uniform(-1, 1, (batch, 3)))
        with torch.no_grad():
            t_pub = per_call(lambda x=x, u=u: robot.dynamics(x, u))
            t_fused = per_call(lambda x=x, u=u: robot._torch_dynamics(x, u))
            t_comp = per_call(lambda x=x, u=u: component_wise(x, u))
            err = float((robot._torch_dynamics(x, u) - component_wise(x, u)).abs().max())
            rows = [("dynamics (public, fused)", t_pub, ""), ("fused rhs", t_fused, f"{t_comp / t_fused:.2f}x"),
                    ("component-wise rhs", t_comp, "")]
            for name, fn in compiled.items():
                start = time.perf_counter()
                fn(x, u)
                first = time.perf_counter() - start
                rows.append((f"compiled {name} (1st {first:.1f} s)", per_call(lambda fn=fn, x=x, u=u: fn(x, u)), ""))
        for what, t, ratio in rows:
            print(f"{what + ', batch ' + str(batch):<36}{t * 1e6:>11.1f} us{t / batch * 1e9:>11.1f} ns{ratio:>12}")
        print(f"{'  max |fused - component-wise|':<36}{err:>14.1e}")
    f = robot.casadi_dynamics()
    x, u = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 3)
    t = per_call(lambda: f(x, u))
    print(f"{'casadi SX call (numpy in)':<36}{t * 1e6:>11.1f} us{t * 1e9:>11.1f} ns")
    fmap = f.map(300)
    xs, us = rng.uniform(-1, 1, (6, 300)), rng.uniform(-1, 1, (3, 300))
    t = per_call(lambda: fmap(xs, us))
    print(f"{'casadi map(300)':<36}{t * 1e6:>11.1f} us{t / 300 * 1e9:>11.1f} ns")


if __name__ == "__main__":
    main()
