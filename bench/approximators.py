"""Benchmark of the approximator backends and the training-data filters.

For each backend and training size: fit time, prediction time of mean+variance
for 10,000 states and of the mean alone for 300 states (the closed-loop
simulation's batch), the QR filter's time (40 new points offered to the
training set, kernel of the fitted model), and peak memory (each case runs in
its own process; ``peak`` is its maximum RSS, ``extra`` that minus the RSS
after imports and data).  For the GP also: the time of one marginal
likelihood + gradient evaluation through GPyTorch against a plain
``torch.linalg.cholesky`` implementation at the same size (same process), a
warm-started refit after 40 more points, and the error of GPyTorch's fast
predictive variances against the exact ones.  A final section compares QR
with column pivoting and LAPACK's pivoted Cholesky on 4000 points.

Data: the smooth 6-D -> 3-D test function of ``approximators.testing`` on
uniform random states in ``[-1, 1]^6``.

    .venv/bin/python bench/approximators.py            # everything (~10 min on 2 cores)
    .venv/bin/python bench/approximators.py --quick    # small sizes only
    .venv/bin/python bench/approximators.py --out bench/out/approximators.json --plot bench/out/approximators.png
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def best_of(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def make_backend(name: str):
    from approximators import DeepEnsemble, ExactGP, MCDropoutMLP

    if name == "gp":
        return ExactGP()
    if name == "mc_dropout":
        return MCDropoutMLP(max_epochs=300, patience=30)
    if name == "ensemble":
        return DeepEnsemble(max_epochs=300, patience=30)
    raise ValueError(name)


def dense_mll_and_grad(x, y, log_ls, log_os, log_noise) -> float:
    """Negative exact marginal log likelihood of n_out independent ARD-RBF GPs and its gradient (plain torch)."""
    import torch

    params = [p.detach().clone().requires_grad_(True) for p in (log_ls, log_os, log_noise)]
    ls, os_, noise = (p.exp() for p in params)
    z = x.unsqueeze(0) / ls.unsqueeze(1)  # (n_out, N, d)
    sq = torch.cdist(z, z).square()
    K = os_.reshape(-1, 1, 1) * torch.exp(-0.5 * sq) + noise.reshape(-1, 1, 1) * torch.eye(x.shape[0], dtype=x.dtype)
    L = torch.linalg.cholesky(K)
    alpha = torch.cholesky_solve(y.unsqueeze(-1), L)
    nll = 0.5 * (y.unsqueeze(-1) * alpha).sum() + torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum()
    nll = nll + 0.5 * y.numel() * math.log(2 * math.pi)
    nll.backward()
    return float(nll.detach())


def gp_extras(gp, x, u, res: dict) -> None:
    import gpytorch
    import torch

    from approximators.gp import _exact_settings
    from approximators.testing import make_data

    model = gp._model
    xn = gp.input_standardizer.transform(x)
    yn = gp.output_standardizer.transform(u).T.contiguous()
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    s1, s2, s3 = _exact_settings()

    def gpyt():
        model.zero_grad()
        with s1, s2, s3:
            loss = -mll(model(model.train_inputs[0]), model.train_targets).sum()
        loss.backward()

    ls = gp.lengthscale.log()
    os_ = gp.outputscale.log()
    noise = gp.noise.log()
    mean = model.mean_module.constant.detach().reshape(-1, 1)
    res["mll_grad_gpytorch_s"] = best_of(gpyt, 3)
    res["mll_grad_dense_s"] = best_of(lambda: dense_mll_and_grad(xn, yn - mean, ls, os_, noise), 3)
    res["mll_ratio"] = res["mll_grad_gpytorch_s"] / res["mll_grad_dense_s"]
    model.eval()
    # GPyTorch's fast predictive variances (LOVE) against the exact ones
    xt, _ = make_data(1000, seed=5)
    exact = gp.posterior(xt).variance
    zt = gp.input_standardizer.transform(xt)
    with torch.no_grad(), gpytorch.settings.fast_pred_var(True), gpytorch.settings.max_cholesky_size(0):
        fast = gp.output_standardizer.inverse_variance(model(zt.expand(3, *zt.shape)).variance.T)
    res["fast_pred_var_median_rel_err"] = float(((fast - exact).abs() / exact).median())
    # warm-started refit after one more trajectory's worth of points
    x_new, u_new = make_data(40, seed=99)
    report = gp.fit(torch.cat([x, x_new]), torch.cat([u, u_new]))
    res["warm_refit_s"] = report.wall_time
    res["warm_refit_iters"] = report.iterations


def run_one(backend: str, n: int) -> dict:
    import torch

    torch.set_num_threads(2)
    from approximators import QRFilter
    from approximators.testing import make_data

    x, u = make_data(n, seed=0)
    x_test, _ = make_data(10_000, seed=1)
    base = rss_mib()
    approx = make_backend(backend)
    report = approx.fit(x, u)
    res = {"backend": backend, "n": n, "fit_s": report.wall_time, "fit_iters": report.iterations}
    res["predict_10k_mean_var_s"] = best_of(lambda: approx.posterior(x_test), 2)
    x300 = x_test[:300]
    res["predict_300_mean_ms"] = 1e3 * best_of(lambda: approx.predict_mean(x300), 20)
    if backend == "mc_dropout":  # dropout-free network instead of the 50-pass MC mean
        approx.fast_mean = True
        res["predict_300_fast_mean_ms"] = 1e3 * best_of(lambda: approx.predict_mean(x300), 20)
        approx.fast_mean = False
    flt = QRFilter(tol=1e-9)
    t = time.perf_counter()
    result = flt.select(x[:-40], x[-40:], kernel=approx)
    res["qr_filter_s"] = time.perf_counter() - t
    res["qr_kept_total"] = result.n_total
    if backend == "gp":
        gp_extras(approx, x, u, res)
    res["peak_rss_mib"] = rss_mib()
    res["extra_rss_mib"] = rss_mib() - base
    return res


def run_filters(n: int) -> list[dict]:
    """QR vs pivoted Cholesky on the kernel of ``n`` points with lengthscales fitted on 1000 of them."""
    import numpy as np
    import torch

    torch.set_num_threads(2)
    from approximators import ExactGP
    from approximators.filters import kernel_matrix, pivoted_cholesky_columns, qr_independent_columns
    from approximators.testing import make_data

    x, u = make_data(n, seed=0)
    gp = ExactGP(max_iter=50)
    gp.fit(x[:1000], u[:1000])
    K = kernel_matrix(gp, x, 1.0)
    rows = []
    for tol in (1e-6, 1e-8, 1e-10):
        row = {"n": n, "tol": tol}
        for name, fn in (("qr", qr_independent_columns), ("pivoted_cholesky", pivoted_cholesky_columns)):
            Kc = np.array(K, copy=True)
            t = time.perf_counter()
            cols = fn(Kc, tol)
            row[f"{name}_s"] = time.perf_counter() - t
            row[f"{name}_kept"] = int(cols.size)
            sub = K[np.ix_(np.sort(cols), np.sort(cols))]
            row[f"{name}_cond"] = float(np.linalg.cond(sub))
        rows.append(row)
    return rows


def child(args: list[str]) -> dict | list:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, __file__, *args], capture_output=True, text=True, env=env, cwd=ROOT)
    if out.returncode != 0:
        raise RuntimeError(out.stderr[-3000:])
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="sizes 500 and 1000 only, filters on 2000 points")
    parser.add_argument("--backends", nargs="+", default=["gp", "mc_dropout", "ensemble"],
                        choices=["gp", "mc_dropout", "ensemble"], help="backends to run")
    parser.add_argument("--no-filters", action="store_true", help="skip the QR / pivoted Cholesky comparison")
    parser.add_argument("--out", type=Path, help="write the raw figures as JSON")
    parser.add_argument("--plot", type=Path, help="write a PNG of times and filter counts (matplotlib, Agg)")
    parser.add_argument("--one", nargs=2, metavar=("BACKEND", "N"), help=argparse.SUPPRESS)
    parser.add_argument("--filters", type=int, metavar="N", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        print(json.dumps(run_one(args.one[0], int(args.one[1]))))
        return
    if args.filters:
        print(json.dumps(run_filters(args.filters)))
        return

    from tqdm import tqdm

    sizes = {"gp": [500, 1000, 2000], "mc_dropout": [500, 1000, 2000, 4000], "ensemble": [500, 1000, 2000, 4000]}
    if args.quick:
        sizes = {k: [500, 1000] for k in sizes}
    sizes = {k: v for k, v in sizes.items() if k in args.backends}
    cases = [(b, n) for b, ns in sizes.items() for n in ns]
    rows = []
    for backend, n in tqdm(cases, desc="approximator cases"):
        rows.append(child(["--one", backend, str(n)]))
    print("\n| backend | N | fit (s) | iters/epochs | mean+var 10k (s) | mean 300 (ms) | QR filter (s) "
          "| QR kept | peak RSS (MiB) | extra RSS (MiB) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['backend']} | {r['n']} | {r['fit_s']:.2f} | {r['fit_iters']} | {r['predict_10k_mean_var_s']:.3f} "
              f"| {r['predict_300_mean_ms']:.2f} | {r['qr_filter_s']:.2f} | {r['qr_kept_total']} "
              f"| {r['peak_rss_mib']:.0f} | {r['extra_rss_mib']:.0f} |")
    fast = [f"N={r['n']}: {r['predict_300_fast_mean_ms']:.2f} ms" for r in rows if r["backend"] == "mc_dropout"]
    print("\nMC dropout with fast_mean=True (dropout-free network), mean for 300 states: " + ", ".join(fast))
    print("\n| GP N | MLL+grad GPyTorch (s) | MLL+grad dense torch.linalg (s) | ratio | warm refit +40 (s) "
          "| warm iters | fast_pred_var median rel. error |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        if r["backend"] == "gp":
            print(f"| {r['n']} | {r['mll_grad_gpytorch_s']:.3f} | {r['mll_grad_dense_s']:.3f} | {r['mll_ratio']:.2f} "
                  f"| {r['warm_refit_s']:.2f} | {r['warm_refit_iters']} | {r['fast_pred_var_median_rel_err']:.2e} |")
    n_f = 2000 if args.quick else 4000
    frows = [] if args.no_filters else child(["--filters", str(n_f)])
    print(f"\n| filter on {n_f} points, tol | QR (s) | QR kept | QR cond | pivoted Cholesky (s) | PC kept | PC cond |")
    print("|---|---|---|---|---|---|---|")
    for r in frows:
        print(f"| {r['tol']:.0e} | {r['qr_s']:.2f} | {r['qr_kept']} | {r['qr_cond']:.1e} "
              f"| {r['pivoted_cholesky_s']:.2f} | {r['pivoted_cholesky_kept']} | {r['pivoted_cholesky_cond']:.1e} |")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"cases": rows, "filters": frows}, indent=1))
    if args.plot and frows:
        plot(rows, frows, args.plot)


def plot(rows: list[dict], frows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 4, figsize=(17, 3.8))
    for backend in dict.fromkeys(r["backend"] for r in rows):
        rs = [r for r in rows if r["backend"] == backend]
        n = [r["n"] for r in rs]
        for ax, key in zip(axes[:3], ("fit_s", "predict_10k_mean_var_s", "predict_300_mean_ms")):
            ax.loglog(n, [r[key] for r in rs], "o-", label=backend)
    for ax, title in zip(axes[:3], ("fit (s)", "mean+variance, 10k states (s)", "mean, 300 states (ms)")):
        ax.set_xlabel("training points N")
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend()
    tol = [r["tol"] for r in frows]
    axes[3].semilogx(tol, [r["qr_kept"] for r in frows], "o-", label="QR, column pivoting")
    axes[3].semilogx(tol, [r["pivoted_cholesky_kept"] for r in frows], "s-", label="pivoted Cholesky")
    axes[3].set_xlabel("tolerance")
    axes[3].set_title(f"points kept of {frows[0]['n']}")
    axes[3].legend()
    axes[3].grid(True, alpha=0.3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    print(f"plot written to {path}")


if __name__ == "__main__":
    main()
