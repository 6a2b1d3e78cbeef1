"""Exact-GP prediction cost against the same-size dense computation in plain torch (one process).

    .venv/bin/python bench/gp_predict.py                       # N = 500, 731, 1000, 2000; batches 1 ... 300
    .venv/bin/python bench/gp_predict.py --n-train 731 --batches 240

For each training size ``N`` an ``ExactGP`` (RBF, ARD, 3 outputs, a few L-BFGS iterations:
the hyperparameters do not matter for the cost) is fitted on the smooth 6-D -> 3-D function of
``approximators.testing``.  Timed, best of ``--repeats`` (each repeat is ``--inner`` calls):

- ``mean``: the public ``gp.predict_mean(x)`` (validation, standardisation, the fast path);
- ``dense mean``: the reference of issue 13, the same arithmetic written plainly: scaled
  ``torch.cdist``, ``exp``, the ``(n_out, N) x (N, 1)`` product, on standardised inputs;
- ``gpytorch mean``: the previous path, the cross kernel through the fitted GPyTorch ``covar_module``
  (object construction and lazy tensors per call), then the same product with ``alpha``;
- ``posterior``: the public ``gp.posterior(x)`` (mean and exact variance);
- ``dense var``: the dense reference plus the triangular solve with the cached Cholesky factor
  (``torch.linalg.solve_triangular``) and the variance sum.

Ratios (ours / dense) are the robust figures on a shared machine; targets: mean <= 2, variance <= 3.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from approximators import ExactGP  # noqa: E402
from approximators.testing import smooth_function  # noqa: E402


def best_of(fn, repeats: int, inner: int) -> float:
    """Best per-call time in seconds over ``repeats`` blocks of ``inner`` calls."""
    fn()
    best = float("inf")
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(inner):
            fn()
        best = min(best, (time.perf_counter() - t) / inner)
    return best


def fitted_gp(n_train: int, seed: int = 0, max_iter: int = 3) -> ExactGP:
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n_train, 6, generator=gen, dtype=torch.float64) * 2 - 1
    gp = ExactGP(max_iter=max_iter)
    gp.fit(x, smooth_function(x))
    return gp


def dense_references(gp: ExactGP):
    """``(mean_fn, var_fn)``: the plain-torch computation on standardised inputs, sharing the GP's cache."""
    c = gp._cache
    ls, x_train = c["lengthscale"], c["x"]
    z = x_train.unsqueeze(0) / ls
    alpha, L, mean, os_ = c["alpha"], c["L"], c["mean"], c["outputscale"]

    def kernel(xn):
        return os_.reshape(-1, 1, 1) * torch.exp(-0.5 * torch.cdist(xn.unsqueeze(0) / ls, z).square())

    def mean_fn(xn):
        return (kernel(xn) @ alpha).squeeze(-1).T + mean

    def var_fn(xn):
        ks = kernel(xn)
        m = (ks @ alpha).squeeze(-1).T + mean
        v = torch.linalg.solve_triangular(L, ks.transpose(-1, -2), upper=False)
        return m, (os_.reshape(-1, 1) - v.square().sum(-2)).T

    def gpytorch_mean_fn(xn):
        n_out = alpha.shape[0]
        ks = gp._model.covar_module(xn.expand(n_out, *xn.shape), x_train.expand(n_out, *x_train.shape)).to_dense()
        return (ks @ alpha).squeeze(-1).T + mean

    return mean_fn, var_fn, gpytorch_mean_fn


def measure(gp: ExactGP, batch: int, repeats: int = 5, inner: int = 20, seed: int = 1) -> dict[str, float]:
    """Per-call seconds of ours and the dense reference for mean and posterior at ``batch`` states."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(batch, 6, generator=gen, dtype=torch.float64) * 2 - 1
    xn = gp.input_standardizer.transform(x)
    mean_fn, var_fn, gpytorch_mean_fn = dense_references(gp)
    with torch.no_grad():
        ref = gp.output_standardizer.inverse(mean_fn(xn))
        err = float((gp.predict_mean(x) - ref).abs().max() / ref.abs().max())
        out = {
            "mean": best_of(lambda: gp.predict_mean(x), repeats, inner),
            "dense_mean": best_of(lambda: mean_fn(xn), repeats, inner),
            "gpytorch_mean": best_of(lambda: gpytorch_mean_fn(xn), repeats, inner),
            "posterior": best_of(lambda: gp.posterior(x), repeats, max(1, inner // 4)),
            "dense_var": best_of(lambda: var_fn(xn), repeats, max(1, inner // 4)),
        }
    out["mean_ratio"] = out["mean"] / out["dense_mean"]
    out["gpytorch_ratio"] = out["gpytorch_mean"] / out["dense_mean"]
    out["var_ratio"] = out["posterior"] / out["dense_var"]
    out["rel_err"] = err
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n-train", type=int, nargs="+", default=[500, 731, 1000, 2000])
    parser.add_argument("--batches", type=int, nargs="+", default=[1, 10, 60, 240, 300])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--inner", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, threads={torch.get_num_threads()}; times per call "
          f"(gpytorch: the previous path / dense); "
          f"targets: mean/dense <= 2, posterior/dense var <= 3")
    print(f"{'N':>5} {'batch':>5} {'mean us':>9} {'dense us':>9} {'ratio':>6} {'gpytorch':>8} "
          f"{'post us':>9} {'dense var us':>12} {'ratio':>6} {'rel err':>8}")
    worst_mean = worst_var = 0.0
    for n in args.n_train:
        gp = fitted_gp(n)
        for b in args.batches:
            r = measure(gp, b, args.repeats, args.inner)
            worst_mean, worst_var = max(worst_mean, r["mean_ratio"]), max(worst_var, r["var_ratio"])
            print(f"{gp.n_train:>5} {b:>5} {r['mean'] * 1e6:>9.0f} {r['dense_mean'] * 1e6:>9.0f} "
                  f"{r['mean_ratio']:>6.2f} {r['gpytorch_ratio']:>8.2f} {r['posterior'] * 1e6:>9.0f} "
                  f"{r['dense_var'] * 1e6:>12.0f} "
                  f"{r['var_ratio']:>6.2f} {r['rel_err']:>8.1e}")
    print(f"worst ratio: mean {worst_mean:.2f} (target <= 2), variance {worst_var:.2f} (target <= 3)")


if __name__ == "__main__":
    main()
