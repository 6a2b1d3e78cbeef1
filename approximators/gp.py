"""Exact GP backend: batch-independent multi-output GPyTorch GP with exact (Cholesky) predictions.

One GP per control output, sharing the inputs; ARD RBF (default) or Matern
kernel with an output scale; Gaussian noise with a lower bound;
hyperparameters by maximising the exact marginal likelihood with L-BFGS or
Adam, warm-started from the previous fit.  After a fit the train covariance
``K + s^2 I`` is factorised once per output (Cholesky, cached); means use the
cached ``alpha = (K + s^2 I)^-1 (y - m)`` and variances the exact triangular
solves ``k(x,x) - k_*^T (K + s^2 I)^-1 k_*`` (GPyTorch's fast predictive
variances are not used).  Everything runs in float64 by default.

Predictions take a fast path in plain torch: the cache also holds the training inputs
scaled by each output's lengthscales, and the cross kernel is one batched matrix
product plus the kernel's elementwise formula (no GPyTorch objects per call); it agrees
with GPyTorch's ``covar_module`` to round-off (``tests/test_gp_fast_path.py``).

With ``refit_every > 1`` (and optionally ``refit_nll_threshold``) fits between
hyperparameter optimisations keep the hyperparameters and extend the Cholesky factor
by the new points (a block update; ``tests/test_gp_incremental.py``).  With ``standardize="at_refit"``
the inputs' and outputs' standardisation is recomputed at the refits only, so that these fits never
convert (and clamp) the hyperparameters and the update is always a block update where the earlier
points are kept.
"""

from __future__ import annotations

import logging
import math
import warnings
from typing import Any

import gpytorch
import torch

from approximators import gp_mll
from approximators.base import Approximator, FitReport, timed
from approximators.filters import DataFilter, QRFilter
from approximators.normalization import Standardizer
from torchtraj.errors import ConfigError, NonFiniteError

log = logging.getLogger(__name__)

_KERNELS = ("rbf", "matern12", "matern32", "matern52")
_OPTIMIZERS = ("lbfgs", "adam")
_MLLS = ("dense", "gpytorch")
_STANDARDIZE = ("every_update", "at_refit")


class _RefitDue(Exception):
    """Internal: a fit under the held standardisation found that the hyperparameters must be refitted;
    :meth:`ExactGP.fit` starts it again with the standardisation recomputed from the data."""


class _BatchGPModel(gpytorch.models.ExactGP):
    """``n_out`` independent GPs over the same inputs, as one GPyTorch batch of shape ``(n_out,)``."""

    def __init__(self, x: torch.Tensor, y: torch.Tensor, likelihood, kernel: str, n_out: int,
                 lengthscale_lower: float = 0.0, lengthscale_prior: tuple[float, float] | None = None) -> None:
        # x (N, d) is expanded to (n_out, N, d) (a view); y is (n_out, N)
        super().__init__(x.expand(n_out, *x.shape), y, likelihood)
        batch = torch.Size([n_out])
        d = x.shape[-1]
        options = {"ard_num_dims": d, "batch_shape": batch}
        if lengthscale_lower > 0:
            options["lengthscale_constraint"] = gpytorch.constraints.GreaterThan(lengthscale_lower)
        if lengthscale_prior is not None:
            options["lengthscale_prior"] = gpytorch.priors.GammaPrior(*lengthscale_prior)
        if kernel == "rbf":
            base = gpytorch.kernels.RBFKernel(**options)
        else:
            nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}[kernel]
            base = gpytorch.kernels.MaternKernel(nu=nu, **options)
        self.mean_module = gpytorch.means.ConstantMean(batch_shape=batch)
        self.covar_module = gpytorch.kernels.ScaleKernel(base, batch_shape=batch)

    def forward(self, x: torch.Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))


def _exact_settings():
    """GPyTorch settings that force dense Cholesky everywhere (no CG, no Lanczos)."""
    return (
        gpytorch.settings.max_cholesky_size(10**9),
        gpytorch.settings.fast_computations(covar_root_decomposition=False, log_prob=False, solves=False),
        gpytorch.settings.fast_pred_var(False),
    )


def _correlation(kernel: str, zs: torch.Tensor, z_aug_t: torch.Tensor) -> torch.Tensor:
    """Unit-scale kernel ``(n_out, n, N)`` between scaled test inputs ``zs (n_out, n, d)`` and the training set.

    ``z_aug_t (n_out, d + 2, N)`` holds the scaled training inputs ``z`` augmented as ``(z, 1, -|z|^2 / 2)``:
    one batched product with ``(zs, -|zs|^2 / 2, 1)`` gives ``-|zs - z|^2 / 2`` (the expansion GPyTorch's
    ``sq_dist`` uses; clamped to non-negative distances for the Matern kernels); the kernels are GPyTorch's
    RBF and Matern formulas.  Without autograd the RBF exponent is taken in place (two passes over the result).
    """
    aug = torch.cat([zs, zs.square().sum(-1, keepdim=True).mul(-0.5), torch.ones_like(zs[..., :1])], -1)
    e = torch.bmm(aug, z_aug_t)  # -d^2 / 2, up to round-off (which may make it slightly positive at d = 0)
    in_place = not e.requires_grad
    if kernel == "rbf":  # exp of a round-off-positive exponent is 1 + O(1e-16): no clamp pass needed
        return e.exp_() if in_place else e.exp()
    e = e.clamp_max_(0.0) if in_place else e.clamp_max(0.0)
    r = e.mul(-2.0).clamp_min_(1e-30).sqrt_() if in_place else e.mul(-2.0).clamp_min(1e-30).sqrt()
    if kernel == "matern12":
        return r.neg().exp()
    if kernel == "matern32":
        sr = r.mul(math.sqrt(3.0))
        return sr.add(1.0).mul(sr.neg().exp())
    sr = r.mul(math.sqrt(5.0))
    return sr.add(1.0).sub(e.mul(10.0 / 3.0)).mul(sr.neg().exp())  # 1 + sqrt5 r + 5/3 r^2, r^2 = -2 e


def _cholesky_solve(L: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """``(L L^T)^-1 b`` for ``L (B, N, N)`` lower triangular, ``b (B, N, k)``: two triangular solves
    (torch's batched ``cholesky_solve`` is an order of magnitude slower on the CPU)."""
    w = torch.linalg.solve_triangular(L, b, upper=False)
    return torch.linalg.solve_triangular(L.transpose(-1, -2), w, upper=True)


def _train_covariance(kernel: str, x1: torch.Tensor, x2: torch.Tensor, lengthscale: torch.Tensor,
                      outputscale: torch.Tensor) -> torch.Tensor:
    """Prior covariance ``(n_out, N1, N2)`` between ``x1 (N1, d)`` and ``x2 (N2, d)`` in plain torch,
    ``lengthscale (n_out, d)``, ``outputscale (n_out,)`` (GPyTorch's kernel to round-off)."""
    ls = lengthscale.reshape(lengthscale.shape[0], 1, -1)
    z1 = x1.unsqueeze(0) / ls
    sq = gp_mll.squared_distances(z1) if x2 is x1 else gp_mll.squared_distances(z1, x2.unsqueeze(0) / ls)
    return outputscale.reshape(-1, 1, 1) * gp_mll.correlation(kernel, sq)


def _prediction_cache(x: torch.Tensor, lengthscale: torch.Tensor, outputscale: torch.Tensor, mean: torch.Tensor,
                      L: torch.Tensor, alpha: torch.Tensor, jitter: float) -> dict[str, torch.Tensor]:
    """Everything a prediction needs that does not depend on the query, for training inputs ``x (N, d)``.

    ``lengthscale (n_out, d)``, ``outputscale (n_out,)``, ``mean (n_out,)``, ``L (n_out, N, N)``
    (Cholesky factor of ``K + s^2 I``), ``alpha (n_out, N, 1)``.
    """
    mean, outputscale, L, alpha = mean.detach(), outputscale.detach(), L.detach(), alpha.detach()
    ls = lengthscale.detach().unsqueeze(1)  # (n_out, 1, d)
    z = (x.unsqueeze(0) / ls).contiguous()  # (n_out, N, d)
    return {
        "x": x,
        "L": L,
        "alpha": alpha,
        "mean": mean,
        "outputscale": outputscale,
        "jitter": torch.tensor(jitter),
        "lengthscale": ls,
        "z": z,
        "z_aug_t": torch.cat([z, torch.ones_like(z[..., :1]), z.square().sum(-1, keepdim=True).mul(-0.5)],
                             -1).transpose(-1, -2).contiguous(),  # (n_out, d + 2, N)
        "alpha_scaled": (outputscale.reshape(-1, 1, 1) * alpha).contiguous(),  # (n_out, N, 1)
        "mean3": mean.reshape(-1, 1, 1),
        "outputscale3": outputscale.reshape(-1, 1, 1),
    }


class ExactGP(Approximator):
    """Exact GP regression from states ``(N, n_x)`` to controls ``(N, n_u)``, one GP per output.

    Args:
        kernel: ``"rbf"`` (default) or ``"matern12"`` / ``"matern32"`` / ``"matern52"``; ARD always.
        noise_init: initial Gaussian noise variance (standardised outputs).
        noise_lower: lower bound of the noise variance.
        lengthscale_init: initial ARD lengthscale (standardised inputs).
        lengthscale_lower: lower bound of the ARD lengthscales (standardised inputs). Data along a
            few trajectories leave lengthscales poorly determined, and an unbounded fit (warm-started
            from a fit on one trajectory) can collapse to ~0.005, interpolating the data with a useless
            policy in between; 0 disables the bound.
        lengthscale_prior: ``[concentration, rate]`` of a Gamma prior on the lengthscales (the fit
            then maximises the marginal likelihood plus the log prior, as BoTorch does by default);
            ``None`` for plain maximum likelihood.  Default Gamma(3, 6) (mean 0.5), which keeps the
            lengthscales of data on a few trajectories from degenerating.
        optimizer: ``"lbfgs"`` (default) or ``"adam"``.
        max_iter: optimiser iterations of a cold fit.
        warm_max_iter: iterations of a warm-started refit (the data grew).
        lr: Adam's learning rate (L-BFGS uses a strong-Wolfe line search with unit step).
        chunk_size: test points per kernel evaluation in predictions.
        data_filter: filter used by :meth:`add_data` (default ``QRFilter(1e-9)``).
        seed: seeds the (deterministic) fit; kept for a uniform interface.
        dtype: ``"float64"`` (default) or ``"float32"``.
        refit_every: optimise the hyperparameters on every ``refit_every``-th fit only (default 1:
            every fit, as before).  The fits in between keep the hyperparameters, fixed in the
            data's own units (with ``standardize="every_update"`` the lengthscales, signal and noise
            variances and constant mean follow the changed standardisation), and extend the cached
            Cholesky factor by the new points with a block update; where the training set is not the
            previous one plus new rows (the filter dropped earlier points) the kept hyperparameters
            are refactorised in full.
        refit_nll_threshold: with ``refit_every > 1``, also refit when the negative marginal log
            likelihood per point (in output units, summed over outputs) at the kept hyperparameters
            exceeds its value at the last refit by more than this many nats; ``None``: never.
        mll: the hyperparameters' objective: ``"dense"`` (default; the exact marginal likelihood in
            plain torch, :mod:`approximators.gp_mll`, equal to GPyTorch's to round-off and several
            times cheaper) or ``"gpytorch"`` (GPyTorch's ``ExactMarginalLogLikelihood``).
        hyper_points: optimise the hyperparameters on a random subset of this many training points
            (seeded by ``seed`` and the data size) when there are more; the posterior is the exact
            one on all the points.  ``None`` (default): on all of them.
        standardize: when the inputs' and outputs' standardisation is recomputed from the data:
            ``"every_update"`` (default) on every fit; a fit that keeps the hyperparameters converts
            them to the new units, and where a lengthscale or the noise sits at its lower bound the
            converted value crosses it, is clamped and the factor is recomputed in full.
            ``"at_refit"``: at the hyperparameter refits (and cold fits) only; the fits in between
            keep the standardisation too, so the hyperparameters are used as they are and the factor
            and the prediction caches are extended by the new rows.  A refit (the schedule's, or one
            that ``refit_nll_threshold`` or a jittered factor calls for) re-standardises on all the
            data and warm-starts from the kept hyperparameters in the previous standardisation.
            The same as ``"every_update"`` with ``refit_every=1``.
    """

    needs_full_batch = True

    def __init__(
        self,
        kernel: str = "rbf",
        noise_init: float = 1e-4,
        noise_lower: float = 1e-6,
        lengthscale_init: float = 1.0,
        lengthscale_lower: float = 0.05,
        lengthscale_prior: list[float] | None = (3.0, 6.0),
        optimizer: str = "lbfgs",
        max_iter: int = 100,
        warm_max_iter: int = 30,
        lr: float = 0.1,
        chunk_size: int = 1000,
        data_filter: DataFilter | None = None,
        seed: int = 0,
        dtype: str = "float64",
        refit_every: int = 1,
        refit_nll_threshold: float | None = None,
        mll: str = "dense",
        hyper_points: int | None = None,
        standardize: str = "every_update",
    ) -> None:
        super().__init__(seed=seed, dtype=dtype, data_filter=data_filter)
        if kernel not in _KERNELS:
            raise ConfigError(f"ExactGP: kernel must be one of {_KERNELS}, got {kernel!r}")
        if optimizer not in _OPTIMIZERS:
            raise ConfigError(f"ExactGP: optimizer must be one of {_OPTIMIZERS}, got {optimizer!r}")
        if not (noise_lower > 0 and noise_init > noise_lower):
            raise ConfigError(f"ExactGP: need 0 < noise_lower < noise_init, got {noise_lower}, {noise_init}")
        if not 0 <= lengthscale_lower < lengthscale_init:
            raise ConfigError(f"ExactGP: need 0 <= lengthscale_lower < lengthscale_init, got {lengthscale_lower}, "
                              f"{lengthscale_init}")
        for name, value in (("lengthscale_init", lengthscale_init), ("lr", lr)):
            if not value > 0:
                raise ConfigError(f"ExactGP: {name} must be > 0, got {value}")
        for name, value in (("max_iter", max_iter), ("warm_max_iter", warm_max_iter), ("chunk_size", chunk_size),
                            ("refit_every", refit_every)):
            if int(value) < 1:
                raise ConfigError(f"ExactGP: {name} must be >= 1, got {value}")
        self.kernel = kernel
        self.noise_init = float(noise_init)
        self.noise_lower = float(noise_lower)
        self.lengthscale_init = float(lengthscale_init)
        self.lengthscale_lower = float(lengthscale_lower)
        if lengthscale_prior is not None and (len(lengthscale_prior) != 2 or min(lengthscale_prior) <= 0):
            raise ConfigError(f"ExactGP: lengthscale_prior must be [concentration > 0, rate > 0], "
                              f"got {lengthscale_prior}")
        self.lengthscale_prior = None if lengthscale_prior is None else [float(v) for v in lengthscale_prior]
        self.optimizer = optimizer
        self.max_iter = int(max_iter)
        self.warm_max_iter = int(warm_max_iter)
        self.lr = float(lr)
        self.chunk_size = int(chunk_size)
        if refit_every != int(refit_every):
            raise ConfigError(f"ExactGP: refit_every must be an integer, got {refit_every}")
        self.refit_every = int(refit_every)
        if refit_nll_threshold is not None and not (math.isfinite(refit_nll_threshold) and refit_nll_threshold >= 0):
            raise ConfigError(f"ExactGP: refit_nll_threshold must be None or a finite number >= 0, "
                              f"got {refit_nll_threshold}")
        self.refit_nll_threshold = None if refit_nll_threshold is None else float(refit_nll_threshold)
        if mll not in _MLLS:
            raise ConfigError(f"ExactGP: mll must be one of {_MLLS}, got {mll!r}")
        self.mll = mll
        if hyper_points is not None and (isinstance(hyper_points, bool) or hyper_points != int(hyper_points)
                                         or int(hyper_points) < 2):
            raise ConfigError(f"ExactGP: hyper_points must be None or an integer >= 2, got {hyper_points!r}")
        self.hyper_points = None if hyper_points is None else int(hyper_points)
        if standardize not in _STANDARDIZE:
            raise ConfigError(f"ExactGP: standardize must be one of {_STANDARDIZE}, got {standardize!r}")
        self.standardize = standardize
        #: what the last hyperparameter optimisation did (evaluations, iterations, points, time)
        self.last_refit: dict[str, Any] | None = None
        self._model: _BatchGPModel | None = None
        self._hyper: dict[str, torch.Tensor] | None = None
        self._cache: dict[str, torch.Tensor] | None = None
        self._pending_cache: dict[str, torch.Tensor] | None = None  # built by a kept-hyperparameter fit
        self._incoming: tuple[Any, Any] | None = None  # the raw (x, u) of the fit in progress
        self._since_refit = 0  # fits that kept the hyperparameters since the last optimisation
        self._nll_at_refit: float | None = None  # data NLL per point (output units) after the last optimisation
        self._held = False  # the fit in progress uses the previous standardisation (standardize="at_refit")
        self._restandardise = False  # the fit in progress was restarted for a refit (standardize="at_refit")

    def _init_args(self) -> dict[str, Any]:
        return {
            "kernel": self.kernel,
            "noise_init": self.noise_init,
            "noise_lower": self.noise_lower,
            "lengthscale_init": self.lengthscale_init,
            "lengthscale_lower": self.lengthscale_lower,
            "lengthscale_prior": self.lengthscale_prior,
            "optimizer": self.optimizer,
            "max_iter": self.max_iter,
            "warm_max_iter": self.warm_max_iter,
            "lr": self.lr,
            "chunk_size": self.chunk_size,
            "refit_every": self.refit_every,
            "refit_nll_threshold": self.refit_nll_threshold,
            "mll": self.mll,
            "hyper_points": self.hyper_points,
            "standardize": self.standardize,
        }

    def _default_filter(self) -> DataFilter:
        return QRFilter(tol=1e-9)

    # ------------------------------------------------------------------ model construction
    def _build(self, xn: torch.Tensor, un: torch.Tensor, hyper: dict[str, torch.Tensor] | None) -> _BatchGPModel:
        n_out = un.shape[1]
        likelihood = gpytorch.likelihoods.GaussianLikelihood(
            batch_shape=torch.Size([n_out]),
            noise_constraint=gpytorch.constraints.GreaterThan(self.noise_lower),
        )
        model = _BatchGPModel(xn, un.T.contiguous(), likelihood, self.kernel, n_out, self.lengthscale_lower,
                              None if self.lengthscale_prior is None else tuple(self.lengthscale_prior))
        model = model.to(device=xn.device, dtype=xn.dtype)
        if hyper is not None:
            model.load_state_dict({k: v.to(device=xn.device, dtype=xn.dtype) for k, v in hyper.items()})
        else:
            model.likelihood.noise = torch.full((n_out, 1), self.noise_init, dtype=xn.dtype, device=xn.device)
            model.covar_module.base_kernel.lengthscale = self.lengthscale_init
            model.covar_module.outputscale = 1.0
            model.mean_module.constant.data.zero_()
        return model

    # ------------------------------------------------------------------ training
    def fit(self, x, u, *args, **kwargs) -> FitReport:
        """As :meth:`Approximator.fit`; the raw pairs are kept for the duration of the call, so that a fit
        that keeps the hyperparameters can match the new rows with the previous training set."""
        self._incoming = (x, u)
        try:
            try:
                return super().fit(x, u, *args, **kwargs)
            except _RefitDue:  # the held standardisation is for kept hyperparameters only
                self._restandardise = True
                return super().fit(x, u, *args, **kwargs)
        finally:
            self._incoming, self._held, self._restandardise = None, False, False

    def _standardizers(self, x: torch.Tensor, u: torch.Tensor) -> tuple[Standardizer, Standardizer]:
        """The previous standardisation where ``standardize="at_refit"`` and this fit is to keep the
        hyperparameters (by the schedule; the factor had no jitter); else one fitted on the data."""
        self._held = (self.standardize == "at_refit" and not self._restandardise and self._fitted
                      and self.refit_every > 1 and self._since_refit + 1 < self.refit_every
                      and self._cache is not None and float(self._cache["jitter"]) == 0.0)
        if self._held:
            return self._x_norm.to(device=x.device, dtype=x.dtype), self._u_norm.to(device=u.device, dtype=u.dtype)
        return super()._standardizers(x, u)

    def _fit(self, xn: torch.Tensor, un: torch.Tensor, warm: bool) -> FitReport:
        start = timed()
        self._pending_cache = None
        if (warm and self.refit_every > 1 and self._since_refit + 1 < self.refit_every
                and not self._restandardise):
            report = self._fit_keeping_hyperparameters(xn, un, start)
            if report is not None:
                return report
        if self._held:
            raise _RefitDue  # caught by fit: the refit re-standardises
        iters = self.warm_max_iter if warm else self.max_iter
        x_h, u_h = self._hyper_subset(xn, un)
        initial = self._hyper if warm else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", gpytorch.utils.warnings.NumericalWarning)
            if self.mll == "dense":
                best, n_iter, n_eval = self._optimise_dense(x_h, u_h, initial, iters)
            else:
                best, n_iter, n_eval = self._optimise_gpytorch(x_h, u_h, initial, iters)
        if best["state"] is None:
            raise NonFiniteError("ExactGP: marginal likelihood was never finite; check the training data")
        model = self._build(xn, un, best["state"])  # the exact posterior on all the data
        model.eval()
        self._model = model
        self._hyper = best["state"]
        self._cache = None
        self._since_refit = 0
        self.last_refit = {"evaluations": n_eval, "iterations": n_iter, "hyper_points": int(x_h.shape[0]),
                           "n_points": int(xn.shape[0]), "mll": self.mll, "optimise_time": timed() - start}
        subset = "" if x_h.shape[0] == xn.shape[0] else f" on {x_h.shape[0]} of {xn.shape[0]} points"
        return FitReport(
            loss=best["loss"], iterations=n_iter, wall_time=timed() - start,
            n_points=int(xn.shape[0]), warm_start=warm,
            message=f"{self.optimizer} ({self.mll}, {n_eval} evaluations{subset}), noise={self.noise.tolist()}",
        )

    def _hyper_subset(self, xn: torch.Tensor, un: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The rows ``(M, n_x)``, ``(M, n_u)`` the hyperparameters are fitted on: all of them, or with
        ``hyper_points`` a random subset of that size (seeded by the approximator's seed and ``N``,
        kept in the data's order)."""
        n = xn.shape[0]
        if self.hyper_points is None or n <= self.hyper_points:
            return xn, un
        gen = torch.Generator().manual_seed(self.seed * 1_000_003 + n)
        idx = torch.randperm(n, generator=gen)[: self.hyper_points].sort().values.to(xn.device)
        return xn[idx], un[idx]

    def _optimise_dense(self, xn: torch.Tensor, un: torch.Tensor, initial: dict[str, torch.Tensor] | None,
                        iters: int) -> tuple[dict[str, Any], int, int]:
        """Hyperparameters by the plain-torch objective (:mod:`approximators.gp_mll`), from ``initial``
        (a GPyTorch state dict) or the defaults; returns ``({"loss", "state"}, iterations, evaluations)``."""
        start = self._build(xn, un, initial)
        start_state = start.state_dict()
        raw = gp_mll.raw_from_state(start_state)
        bounds = gp_mll.bounds_of(start, None if self.lengthscale_prior is None else tuple(self.lengthscale_prior))
        y = un.T.contiguous()
        best: dict[str, Any] = {"loss": math.inf, "state": None}
        count = [0]

        def objective() -> torch.Tensor:
            count[0] += 1
            loss = gp_mll.dense_objective(raw, xn, y, self.kernel, bounds)
            value = float(loss.detach())
            if math.isfinite(value) and value < best["loss"]:
                best["loss"] = value
                best["state"] = gp_mll.state_from_raw(start_state, raw)
            return loss

        n_iter = self._run_optimizer(list(raw.values()), objective, iters)
        return best, n_iter, count[0]

    def _optimise_gpytorch(self, xn: torch.Tensor, un: torch.Tensor, initial: dict[str, torch.Tensor] | None,
                           iters: int) -> tuple[dict[str, Any], int, int]:
        """As :meth:`_optimise_dense` through GPyTorch's ``ExactMarginalLogLikelihood`` (dense Cholesky)."""
        model = self._build(xn, un, initial)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        best: dict[str, Any] = {"loss": math.inf, "state": None}
        model.train()
        x_batch = model.train_inputs[0]
        count = [0]

        def objective() -> torch.Tensor:
            count[0] += 1
            loss = -mll(model(x_batch), model.train_targets).sum()
            value = float(loss.detach())
            if math.isfinite(value) and value < best["loss"]:
                best["loss"] = value
                best["state"] = {k: v.detach().clone() for k, v in model.state_dict().items()}
            return loss

        s1, s2, s3 = _exact_settings()
        with s1, s2, s3:
            n_iter = self._run_optimizer(list(model.parameters()), objective, iters)
        return best, n_iter, count[0]

    def _run_optimizer(self, params: list[torch.Tensor], objective, iters: int) -> int:
        """L-BFGS (strong-Wolfe line search, unit step) or Adam on ``params`` for ``iters`` iterations;
        the final parameters are evaluated too.  A failed Cholesky stops the optimisation early (the
        best parameters seen are kept by ``objective``).  Returns the iterations made."""
        n_iter = 0
        try:
            if self.optimizer == "lbfgs":
                opt = torch.optim.LBFGS(params, lr=1.0, max_iter=iters, line_search_fn="strong_wolfe",
                                        tolerance_grad=1e-6, tolerance_change=1e-9, history_size=20)

                def closure() -> torch.Tensor:
                    opt.zero_grad()
                    loss = objective()
                    loss.backward()
                    return loss

                opt.step(closure)
                n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
            else:
                opt = torch.optim.Adam(params, lr=self.lr)
                for n_iter in range(1, iters + 1):  # noqa: B007 - n_iter is reported
                    opt.zero_grad()
                    loss = objective()
                    loss.backward()
                    opt.step()
            with torch.no_grad():
                objective()  # evaluate the final parameters too
        except (gpytorch.utils.errors.NotPSDError, RuntimeError) as exc:
            log.warning("GP hyperparameter optimisation stopped early: %s", exc)
        return n_iter

    def _after_fit(self) -> None:
        if self._pending_cache is not None:
            self._cache, self._pending_cache = self._pending_cache, None
        else:
            self._factorize()
        if self._since_refit == 0:
            self._nll_at_refit = self._data_nll_per_point(self._cache, self._model.train_targets, self._u_norm)

    # ------------------------------------------------------------------ incremental updates
    def _fit_keeping_hyperparameters(self, xn: torch.Tensor, un: torch.Tensor, start: float) -> FitReport | None:
        """Keep the hyperparameters (in the data's units), update the factor; ``None`` where a refit is needed.

        ``None`` when the new standardisation cannot be reproduced, the factor had jitter, or the
        likelihood per point degraded by more than ``refit_nll_threshold``.  A converted lengthscale
        or noise below its lower bound is put at the bound, and the factor is then recomputed in full.
        Under the held standardisation (``standardize="at_refit"``) nothing is converted: the model is
        the previous hyperparameters on the new data.
        """
        if self._incoming is None or self._cache is None or float(self._cache["jitter"]) != 0.0:
            return None
        x_raw, u_raw = (torch.as_tensor(v).to(dtype=xn.dtype, device=xn.device) for v in self._incoming)
        if self._held:
            u_norm, clamped = self._u_norm, False
            model = self._build(xn, un, self._hyper)
            model.eval()
        else:
            x_norm, u_norm = Standardizer.fit(x_raw), Standardizer.fit(u_raw)
            if not (torch.allclose(x_norm.transform(x_raw), xn, rtol=0.0, atol=1e-12)
                    and torch.allclose(u_norm.transform(u_raw), un, rtol=0.0, atol=1e-12)):
                return None  # the base class standardised differently: refit
            model, clamped = self._converted_model(xn, un, x_norm, u_norm)
        x_old, u_old = self._x_train.to(x_raw), self._u_train.to(u_raw)
        n_old = x_old.shape[0]
        prefix = (n_old <= x_raw.shape[0] and torch.equal(x_raw[:n_old], x_old) and torch.equal(u_raw[:n_old], u_old))
        scale = (self._u_norm.std.to(u_norm.std) / u_norm.std)  # (n_out,) old / new output units (1: held)
        cache = self._extended_cache(model, self._cache, scale, n_old) if prefix and not clamped else None
        how = "block update"
        if cache is None:
            cache, how = self._full_cache(model), "refactorised" + (", clamped to bounds" if clamped else "")
        nll = self._data_nll_per_point(cache, model.train_targets, u_norm)
        if (self.refit_nll_threshold is not None and self._nll_at_refit is not None
                and nll - self._nll_at_refit > self.refit_nll_threshold):
            log.info("ExactGP: NLL per point %.4f exceeds %.4f at the last refit by more than %g: refit",
                     nll, self._nll_at_refit, self.refit_nll_threshold)
            return None
        self._model = model
        self._hyper = {k: v.detach().clone() for k, v in model.state_dict().items()}
        self._pending_cache = cache
        self._since_refit += 1
        return FitReport(
            loss=self._loss(model, cache), iterations=0, wall_time=timed() - start, n_points=int(xn.shape[0]),
            warm_start=True, message=f"kept hyperparameters ({how}, {self._since_refit} since the last refit"
                                     f"{', standardisation held' if self._held else ''}), "
                                     f"noise={self.noise.tolist()}",
        )

    def _converted_model(self, xn, un, x_norm: Standardizer, u_norm: Standardizer) -> tuple[_BatchGPModel, bool]:
        """The current hyperparameters expressed in the new standardisation, on the new data.

        Returns the model and whether a lengthscale or the noise had to be moved inside its lower bound.
        """
        with torch.no_grad():
            a = self._x_norm.std.to(x_norm.std) / x_norm.std  # (d,) old / new input units
            c = self._u_norm.std.to(u_norm.std) / u_norm.std  # (n_out,)
            lengthscale = self.lengthscale * a
            outputscale = self.outputscale * c.square()
            noise = self.noise * c.square()
            raw_mean = self._u_norm.mean.to(u_norm.mean) + self._u_norm.std.to(u_norm.std) * self._cache["mean"]
            mean = (raw_mean - u_norm.mean) / u_norm.std
        # a kept value that crosses its bound in the new units is put just inside it (then the old block changed)
        margin = 1.0 + 1e-8
        inside_ls = lengthscale.clamp_min(self.lengthscale_lower * margin if self.lengthscale_lower > 0 else 0.0)
        inside_noise = noise.clamp_min(self.noise_lower * margin)
        clamped = not (torch.equal(inside_ls, lengthscale) and torch.equal(inside_noise, noise))
        lengthscale, noise = inside_ls, inside_noise
        model = self._build(xn, un, self._hyper)
        n_out = un.shape[1]
        model.covar_module.base_kernel.lengthscale = lengthscale.reshape(n_out, 1, -1)
        model.covar_module.outputscale = outputscale
        model.likelihood.noise = noise.reshape(n_out, 1)
        with torch.no_grad():
            model.mean_module.constant.copy_(mean.reshape(model.mean_module.constant.shape))
        model.eval()
        return model, clamped

    def _extended_cache(self, model: _BatchGPModel, old: dict[str, torch.Tensor], scale: torch.Tensor,
                        n_old: int) -> dict[str, torch.Tensor] | None:
        """Prediction cache for ``model`` whose first ``n_old`` rows are ``old``'s training rows, by a block update.

        With ``K + s^2 I = [[A, B], [B^T, C]]`` and ``A = L_A L_A^T`` (the previous factor times
        ``scale``, the change of output units): ``L = [[L_A, 0], [W^T, chol(C - W^T W)]]`` with
        ``W = L_A^-1 B``.  ``None`` if the Schur complement is not positive definite.  The new factor is
        written once into one fresh tensor (each block copied there; no intermediate concatenations).
        """
        x = model.train_inputs[0]
        y = model.train_targets
        with torch.no_grad():  # an unchanged scale (held standardisation) multiplies by exactly 1: skipped
            L_a = old["L"] if bool((scale == 1).all()) else old["L"] * scale.reshape(-1, 1, 1)
            if x.shape[-2] > n_old:
                x_a, x_b = x[..., :n_old, :], x[..., n_old:, :]
                ls, os_ = self._model_lengthscale(model), model.covar_module.outputscale.detach().reshape(-1)
                new_rows = x_b[0]
                B = _train_covariance(self.kernel, x_a[0], new_rows, ls, os_)
                C = _train_covariance(self.kernel, new_rows, new_rows, ls, os_)
                eye = torch.eye(C.shape[-1], dtype=C.dtype, device=C.device)
                C = C + model.likelihood.noise.reshape(-1, 1, 1) * eye
                W = torch.linalg.solve_triangular(L_a, B, upper=False)
                L_c, info = torch.linalg.cholesky_ex(C - W.transpose(-1, -2) @ W)
                if bool((info > 0).any()):
                    return None
                L = L_a.new_empty(*L_a.shape[:-2], x.shape[-2], x.shape[-2])
                L[..., :n_old, :n_old] = L_a
                L[..., :n_old, n_old:] = 0.0
                L[..., n_old:, :n_old] = W.transpose(-1, -2)
                L[..., n_old:, n_old:] = L_c
            else:
                L = L_a
            mean = model.mean_module.constant.reshape(-1, 1)
            alpha = _cholesky_solve(L, (y - mean).unsqueeze(-1))
            outputscale = model.covar_module.outputscale.detach().reshape(-1)
            lengthscale = model.covar_module.base_kernel.lengthscale.detach().reshape(y.shape[0], -1)
        return _prediction_cache(x[0], lengthscale, outputscale, mean.reshape(-1), L, alpha, 0.0)

    @staticmethod
    def _model_lengthscale(model: _BatchGPModel) -> torch.Tensor:
        """``(n_out, d)`` lengthscales of a batch model."""
        ls = model.covar_module.base_kernel.lengthscale.detach()
        return ls.reshape(ls.shape[0], -1)

    @staticmethod
    def _data_nll_per_point(cache: dict[str, torch.Tensor], y: torch.Tensor, u_norm: Standardizer) -> float:
        """Negative marginal log likelihood of the data per point, in output units, summed over outputs."""
        n = y.shape[-1]
        with torch.no_grad():
            fit = 0.5 * ((y - cache["mean"].reshape(-1, 1)) * cache["alpha"].squeeze(-1)).sum(-1)
            logdet = torch.log(torch.diagonal(cache["L"], dim1=-2, dim2=-1)).sum(-1)
            nll = (fit + logdet) / n + 0.5 * math.log(2 * math.pi) + torch.log(u_norm.std.to(y))
        return float(nll.sum())

    @staticmethod
    def _loss(model: _BatchGPModel, cache: dict[str, torch.Tensor]) -> float:
        """GPyTorch's training objective (``-mll`` per point incl. the log prior, summed over outputs) from a cache."""
        y = model.train_targets
        n = y.shape[-1]
        with torch.no_grad():
            fit = 0.5 * ((y - cache["mean"].reshape(-1, 1)) * cache["alpha"].squeeze(-1)).sum(-1)
            logdet = torch.log(torch.diagonal(cache["L"], dim1=-2, dim2=-1)).sum(-1)
            log_prior = 0.0  # per output, as GPyTorch adds it: each batch member's own parameters
            for _, module, prior, closure, _ in model.named_priors():
                term = prior.log_prob(closure(module))
                log_prior = log_prior + term.reshape(*term.shape[:1], -1).sum(-1)
            nll = fit + logdet + 0.5 * n * math.log(2 * math.pi) - log_prior
        return float((nll / n).sum())

    # ------------------------------------------------------------------ exact posterior
    def _factorize(self) -> None:
        """Cache the Cholesky factor ``L (n_out, N, N)`` of ``K + s^2 I`` and ``alpha (n_out, N, 1)``."""
        self._pending_cache = None
        self._cache = self._full_cache(self._model)

    def _full_cache(self, model: _BatchGPModel) -> dict[str, torch.Tensor]:
        """Prediction cache of ``model`` from a fresh Cholesky factorisation (jitter added where needed)."""
        x = model.train_inputs[0]
        y = model.train_targets
        with torch.no_grad():
            rows = x[0]
            K = _train_covariance(self.kernel, rows, rows, self._model_lengthscale(model),
                                  model.covar_module.outputscale.detach().reshape(-1))
            noise = model.likelihood.noise.reshape(-1, 1, 1)
            eye = torch.eye(K.shape[-1], dtype=K.dtype, device=K.device)
            Kn = K + noise * eye
            L, info = torch.linalg.cholesky_ex(Kn)
            jitter = 0.0
            while bool((info > 0).any()):
                jitter = 1e-10 if jitter == 0.0 else jitter * 10
                if jitter > 1e-3:
                    raise NonFiniteError("ExactGP: train covariance is not positive definite even with jitter")
                L, info = torch.linalg.cholesky_ex(Kn + jitter * eye)
            mean = model.mean_module.constant.reshape(-1, 1)
            alpha = _cholesky_solve(L, (y - mean).unsqueeze(-1))
        if jitter:
            log.warning("ExactGP: added jitter %.1e to the train covariance", jitter)
        outputscale = model.covar_module.outputscale.detach().reshape(-1)
        lengthscale = model.covar_module.base_kernel.lengthscale.detach().reshape(y.shape[0], -1)
        return _prediction_cache(x[0], lengthscale, outputscale, mean.reshape(-1), L, alpha, jitter)

    def _cross(self, xs: torch.Tensor) -> torch.Tensor:
        """Cross covariance ``(n_out, n, N)`` between test ``xs (n, d)`` and training inputs."""
        c = self._cache
        return _correlation(self.kernel, xs.unsqueeze(0) / c["lengthscale"], c["z_aug_t"]) * c["outputscale3"]

    def _block_rows(self) -> int:
        """Test points per kernel block: ``chunk_size`` at most, and a block ``(n_out, rows, N)`` of about 1 MiB
        (cache-sized; larger blocks make every elementwise pass a trip to memory)."""
        n_out, n_train = self._cache["z"].shape[:2]
        return max(1, min(self.chunk_size, max(32, (1 << 20) // (8 * n_out * n_train))))

    def _predict_mean(self, xn: torch.Tensor) -> torch.Tensor:
        """Fast path: ``m + k(x*, X) alpha`` from the cached scaled inputs, in plain torch ops."""
        c = self._cache
        out = []
        for chunk in xn.split(self._block_rows()):
            k0 = _correlation(self.kernel, chunk.unsqueeze(0) / c["lengthscale"], c["z_aug_t"])
            out.append(torch.baddbmm(c["mean3"], k0, c["alpha_scaled"]).squeeze(-1).T)
        return out[0] if len(out) == 1 else torch.cat(out)

    def _posterior(self, xn: torch.Tensor):
        means, variances = [], []
        c = self._cache
        L = c["L"]
        for chunk in xn.split(self.chunk_size):  # the triangular solve prefers many right-hand sides
            ks = self._cross(chunk)
            means.append(torch.baddbmm(c["mean3"], ks, c["alpha"]).squeeze(-1).T)
            v = torch.linalg.solve_triangular(L, ks.transpose(-1, -2), upper=False)
            var = c["outputscale"].reshape(-1, 1) - v.square().sum(dim=-2)
            variances.append(var.T.clamp_min(0.0))
        mean, var = torch.cat(means), torch.cat(variances)

        def sampler(num: int) -> torch.Tensor:
            return self._joint_samples(xn, mean, num)

        return mean, var, sampler

    def _joint_samples(self, xn: torch.Tensor, mean: torch.Tensor, num: int) -> torch.Tensor:
        """Joint posterior samples ``(num, n, n_out)`` of the latent function (dense ``n x n`` covariance)."""
        with torch.no_grad():
            n_out = self._cache["L"].shape[0]
            ks = self._cross(xn)
            v = torch.linalg.solve_triangular(self._cache["L"], ks.transpose(-1, -2), upper=False)
            kss = self._model.covar_module(xn.expand(n_out, *xn.shape)).to_dense()
            cov = kss - v.transpose(-1, -2) @ v
            cov = 0.5 * (cov + cov.transpose(-1, -2))
            eye = torch.eye(xn.shape[0], dtype=xn.dtype, device=xn.device)
            for jitter in (1e-10, 1e-8, 1e-6, 1e-4):
                Lc, info = torch.linalg.cholesky_ex(cov + jitter * eye)
                if not bool((info > 0).any()):
                    break
            gen = self._active_generator  # the caller's generator, else the global RNG: fresh draws
            eps = torch.randn((num, n_out, xn.shape[0], 1), generator=gen, dtype=xn.dtype, device=xn.device)
            draws = (Lc @ eps).squeeze(-1)  # (num, n_out, n)
        return draws.transpose(-1, -2) + mean

    # ------------------------------------------------------------------ hyperparameters / kernel
    @property
    def lengthscale(self) -> torch.Tensor:
        """Fitted ARD lengthscales ``(n_out, n_x)`` in standardised input units."""
        return self._model.covar_module.base_kernel.lengthscale.detach().reshape(self._n_outputs, -1)

    @property
    def outputscale(self) -> torch.Tensor:
        """``(n_out,)`` signal variances (standardised outputs)."""
        return self._model.covar_module.outputscale.detach().reshape(-1)

    @property
    def noise(self) -> torch.Tensor:
        """``(n_out,)`` noise variances (standardised outputs)."""
        return self._model.likelihood.noise.detach().reshape(-1)

    def kernel_matrix(self, x1, x2) -> torch.Tensor | None:
        """Prior covariance ``(n_out, N1, N2)`` of the fitted kernels between raw inputs (no noise)."""
        if not self._fitted:
            return None
        with torch.no_grad():
            z1 = self._x_norm.transform(torch.as_tensor(x1).to(dtype=self._dtype, device=self._device))
            z2 = z1 if x2 is x1 else self._x_norm.transform(
                torch.as_tensor(x2).to(dtype=self._dtype, device=self._device))
            return _train_covariance(self.kernel, z1, z2, self.lengthscale, self.outputscale)

    # ------------------------------------------------------------------ state
    def _model_state(self) -> dict[str, Any]:
        return {"hyper": {k: v.detach().cpu().clone() for k, v in self._hyper.items()},
                "since_refit": self._since_refit, "nll_at_refit": self._nll_at_refit}

    def _load_model_state(self, state: dict[str, Any]) -> None:
        xn = self._x_norm.transform(self._x_train)
        un = self._u_norm.transform(self._u_train)
        self._hyper = {k: v.clone() for k, v in state["hyper"].items()}
        self._model = self._build(xn, un, self._hyper)
        self._model.eval()
        self._since_refit = int(state.get("since_refit", 0))
        self._nll_at_refit = state.get("nll_at_refit")

    def _mean_module(self) -> torch.nn.Module:
        """The fast path's mean as a plain torch module (a copy of the prediction cache; no chunking)."""
        import functools

        from approximators.means import KernelMean

        c = self._cache
        return KernelMean(functools.partial(_correlation, self.kernel), c["lengthscale"], c["z_aug_t"],
                          c["mean3"], c["alpha_scaled"])

    def _move(self, device: torch.device) -> None:
        if self._model is not None:
            self._model = self._model.to(device)
            self._model.set_train_data(
                self._model.train_inputs[0].to(device), self._model.train_targets.to(device), strict=False
            )
            self._hyper = {k: v.to(device) for k, v in self._hyper.items()}
            self._factorize()
