"""Time per batched torch dynamics evaluation (batch 1, 300, 30000) and per CasADi call.

    .venv/bin/python bench/dynamics.py
"""

from __future__ import annotations

import timeit

import numpy as np
import torch

from torchtraj.systems import ManutecR3


def per_call(fn, min_time: float = 0.5) -> float:
    timer = timeit.Timer(fn)
    number, _ = timer.autorange()
    number = max(number, int(number * min_time / 0.2))
    return min(timer.repeat(repeat=5, number=number)) / number


def main() -> None:
    torch.set_num_threads(1)
    robot = ManutecR3()
    rng = np.random.default_rng(0)
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}, float64")
    print(f"{'what':<28}{'per call':>14}{'per state':>14}")
    for batch in (1, 300, 30000):
        x = torch.tensor(rng.uniform(-1, 1, (batch, 6)))
        u = torch.tensor(rng.uniform(-1, 1, (batch, 3)))
        with torch.no_grad():
            t = per_call(lambda x=x, u=u: robot.dynamics(x, u))
        print(f"{'torch batch ' + str(batch):<28}{t * 1e6:>11.1f} us{t / batch * 1e9:>11.1f} ns")
    f = robot.casadi_dynamics()
    x, u = rng.uniform(-1, 1, 6), rng.uniform(-1, 1, 3)
    t = per_call(lambda: f(x, u))
    print(f"{'casadi SX call (numpy in)':<28}{t * 1e6:>11.1f} us{t * 1e9:>11.1f} ns")
    fmap = f.map(300)
    xs, us = rng.uniform(-1, 1, (6, 300)), rng.uniform(-1, 1, (3, 300))
    t = per_call(lambda: fmap(xs, us))
    print(f"{'casadi map(300)':<28}{t * 1e6:>11.1f} us{t / 300 * 1e9:>11.1f} ns")


if __name__ == "__main__":
    main()
