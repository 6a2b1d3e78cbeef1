"""Cost of the exact GP's hyperparameter refit and kept-hyperparameter update, against the arithmetic.

The yardstick (issue 25): one exact marginal-likelihood-and-gradient evaluation at N points in
plain torch in this process (a batched dense Cholesky of the three outputs' ``K + s^2 I``, the
triangular solve, the log-determinant, and the backward pass through them).  Printed per line: the
wall time, and its ratio to the yardstick.

    .venv/bin/python bench/gp_refit.py                 # N = 1500, 6 inputs, 3 outputs
    .venv/bin/python bench/gp_refit.py --n 1000 --repeats 3
    .venv/bin/python bench/gp_refit.py --skip-full      # only the subset refit, the update and the filters

Data: smooth saturated (bang-bang-like) controls of random states, like the Manutec r3 training
sets.  A warm refit starts from hyperparameters fitted on the first ``N - 40`` points (as in the
learning loop), and the update adds the last 40 points with the hyperparameters kept: with the
standardisation recomputed (``standardize="every_update"``, the default) and held (``"at_refit"``).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/approximators.py shadows the package
from approximators import ExactGP, gp_mll  # noqa: E402
from approximators.filters import PivotedCholeskyFilter, QRFilter  # noqa: E402


def data(n: int, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """States ``(n, 6)`` and saturated controls ``(n, 3)``."""
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 6, generator=g, dtype=torch.float64) * 2 - 1
    w = torch.randn(6, 3, generator=g, dtype=torch.float64)
    u = torch.tanh(3.0 * torch.sin(2.0 * x) @ w)
    return x, u


def best_of(fn, repeats: int, setup=None) -> float:
    """Minimum (fewer than 3 repeats) or median wall time of ``fn()``; ``setup()`` runs before each, untimed."""
    times = []
    for _ in range(repeats):
        if setup is not None:
            setup()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times) if repeats < 3 else statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1500)
    parser.add_argument("--hyper_points", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--skip-full", action="store_true",
                        help="leave out the two refits on all N points (GPyTorch's and the dense objective's)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    n, new = args.n, 40
    x, u = data(n)
    xn = (x - x.mean(0)) / x.std(0)
    un = (u - u.mean(0)) / u.std(0)

    # the yardstick: one plain-torch likelihood and gradient at N points (GPyTorch's parametrisation)
    probe = ExactGP(lengthscale_lower=0.5)
    raw = gp_mll.raw_from_state(probe._build(xn, un, None).state_dict())
    bounds = gp_mll.Bounds(0.5, 1e-6, (3.0, 6.0))

    def one_evaluation() -> None:
        for v in raw.values():
            v.grad = None
        gp_mll.dense_objective(raw, xn, un.T.contiguous(), "rbf", bounds).backward()

    one_evaluation()
    unit = best_of(one_evaluation, max(3, args.repeats))
    print(f"N = {n}, 6 inputs, 3 outputs, {torch.get_num_threads()} thread(s)")
    print(f"{'yardstick: one exact likelihood + gradient (plain torch)':60s} {unit * 1e3:9.1f} ms   1.00x")

    def line(name: str, seconds: float, extra: str = "") -> None:
        print(f"{name:60s} {seconds * 1e3:9.1f} ms {seconds / unit:6.2f}x  {extra}")

    settings = {"lengthscale_lower": 0.5, "refit_every": 5}
    variants = [("gpytorch", {"mll": "gpytorch"}), ("dense", {"mll": "dense"})] if not args.skip_full else []
    variants.append((f"dense, hyperparameters on {args.hyper_points}",
                     {"mll": "dense", "hyper_points": args.hyper_points}))
    for label, kwargs in variants:
        gp = ExactGP(**settings, **kwargs)
        gp.fit(x[: n - new], u[: n - new])  # the previous fit (cold)
        state = gp.state_dict()

        def restore(gp=gp, state=state) -> None:
            gp.load_state_dict(state)  # the previous fit (its factorisation is not timed)
            gp._since_refit = gp.refit_every  # force the hyperparameter optimisation

        t = best_of(lambda gp=gp: gp.fit(x, u), args.repeats, restore)
        info = gp.last_refit
        line(f"warm refit, {label}", t, f"{info['evaluations']} likelihood evaluations on {info['hyper_points']}")

    gp = ExactGP(**settings, hyper_points=args.hyper_points)
    gp.fit(x[: n - new], u[: n - new])
    state = gp.state_dict()

    for mode in ("every_update", "at_refit"):  # the same previous fit, standardised anew or held
        start = {**state, "config": {**state["config"], "standardize": mode}}
        reports: list = []
        t = best_of(lambda reports=reports: reports.append(gp.fit(x, u)), args.repeats,
                    lambda start=start: gp.load_state_dict(start))
        how = reports[-1].message.split("(")[1].split(")")[0]  # "block update, ..." or "refactorised, ..."
        line(f"update keeping hyperparameters (+{new} points), {mode}", t, how)
    gp.load_state_dict(state)
    for flt in (QRFilter(1e-9), PivotedCholeskyFilter(1e-9)):
        t = best_of(lambda flt=flt: flt.select(x[: n - new], x[n - new:], kernel=gp), args.repeats)
        line(f"data filter {type(flt).__name__} on {n} points", t)


if __name__ == "__main__":
    main()
