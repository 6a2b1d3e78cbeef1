"""Exact GP backend: batch-independent multi-output GPyTorch GP with exact (Cholesky) predictions.

One GP per control output, sharing the inputs; ARD RBF (default) or Matern
kernel with an output scale; Gaussian noise with a lower bound;
hyperparameters by maximising the exact marginal likelihood with L-BFGS or
Adam, warm-started from the previous fit.  After a fit the train covariance
``K + s^2 I`` is factorised once per output (Cholesky, cached); means use the
cached ``alpha = (K + s^2 I)^-1 (y - m)`` and variances the exact triangular
solves ``k(x,x) - k_*^T (K + s^2 I)^-1 k_*`` (GPyTorch's fast predictive
variances are not used).  Everything runs in float64 by default.
"""

from __future__ import annotations

import logging
import math
import warnings
from typing import Any

import gpytorch
import torch

from approximators.base import Approximator, FitReport, timed
from approximators.filters import DataFilter, QRFilter
from torchtraj.errors import ConfigError, NonFiniteError

log = logging.getLogger(__name__)

_KERNELS = ("rbf", "matern12", "matern32", "matern52")
_OPTIMIZERS = ("lbfgs", "adam")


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


def _correlation(kernel: str, zs: torch.Tensor, z: torch.Tensor, z_sq: torch.Tensor) -> torch.Tensor:
    """Unit-scale kernel ``(n_out, n, N)`` between scaled test ``zs (n_out, n, d)`` and train ``z (n_out, N, d)``.

    ``z_sq (n_out, 1, N)`` holds the squared norms of the scaled training inputs.  Squared distances
    come from one batched matrix product (``|a|^2 + |b|^2 - 2 a.b``, clamped at 0), as GPyTorch's
    ``sq_dist`` computes them; the kernels are GPyTorch's RBF and Matern formulas.
    """
    d2 = torch.baddbmm(z_sq, zs, z.transpose(-1, -2), alpha=-2.0).add_(zs.square().sum(-1, keepdim=True))
    d2 = d2.clamp_min(0.0)
    if kernel == "rbf":
        return d2.mul(-0.5).exp()
    r = d2.clamp_min(1e-30).sqrt()
    if kernel == "matern12":
        return r.neg().exp()
    if kernel == "matern32":
        sr = r.mul(math.sqrt(3.0))
        return sr.add(1.0).mul(sr.neg().exp())
    sr = r.mul(math.sqrt(5.0))
    return sr.add(1.0).add(d2.mul(5.0 / 3.0)).mul(sr.neg().exp())


def _prediction_cache(x: torch.Tensor, lengthscale: torch.Tensor, outputscale: torch.Tensor, mean: torch.Tensor,
                      L: torch.Tensor, alpha: torch.Tensor, jitter: float) -> dict[str, torch.Tensor]:
    """Everything a prediction needs that does not depend on the query, for training inputs ``x (N, d)``.

    ``lengthscale (n_out, d)``, ``outputscale (n_out,)``, ``mean (n_out,)``, ``L (n_out, N, N)``
    (Cholesky factor of ``K + s^2 I``), ``alpha (n_out, N, 1)``.
    """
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
        "z_sq": z.square().sum(-1).unsqueeze(1),  # (n_out, 1, N)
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
        for name, value in (("max_iter", max_iter), ("warm_max_iter", warm_max_iter), ("chunk_size", chunk_size)):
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
        self._model: _BatchGPModel | None = None
        self._hyper: dict[str, torch.Tensor] | None = None
        self._cache: dict[str, torch.Tensor] | None = None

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
    def _fit(self, xn: torch.Tensor, un: torch.Tensor, warm: bool) -> FitReport:
        start = timed()
        model = self._build(xn, un, self._hyper if warm else None)
        mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
        iters = self.warm_max_iter if warm else self.max_iter
        best: dict[str, Any] = {"loss": math.inf, "state": None}
        model.train()
        x_batch = model.train_inputs[0]

        def objective() -> torch.Tensor:
            loss = -mll(model(x_batch), model.train_targets).sum()
            value = float(loss.detach())
            if math.isfinite(value) and value < best["loss"]:
                best["loss"] = value
                best["state"] = {k: v.detach().clone() for k, v in model.state_dict().items()}
            return loss

        n_iter = 0
        s1, s2, s3 = _exact_settings()
        with s1, s2, s3, warnings.catch_warnings():
            warnings.simplefilter("ignore", gpytorch.utils.warnings.NumericalWarning)
            try:
                if self.optimizer == "lbfgs":
                    opt = torch.optim.LBFGS(
                        model.parameters(), lr=1.0, max_iter=iters, line_search_fn="strong_wolfe",
                        tolerance_grad=1e-6, tolerance_change=1e-9, history_size=20,
                    )

                    def closure() -> torch.Tensor:
                        opt.zero_grad()
                        loss = objective()
                        loss.backward()
                        return loss

                    opt.step(closure)
                    n_iter = int(opt.state[opt._params[0]].get("n_iter", 0))
                else:
                    opt = torch.optim.Adam(model.parameters(), lr=self.lr)
                    for n_iter in range(1, iters + 1):  # noqa: B007 - n_iter is reported
                        opt.zero_grad()
                        loss = objective()
                        loss.backward()
                        opt.step()
                objective()  # evaluate the final parameters too
            except (gpytorch.utils.errors.NotPSDError, RuntimeError) as exc:
                log.warning("GP hyperparameter optimisation stopped early: %s", exc)
        if best["state"] is None:
            raise NonFiniteError("ExactGP: marginal likelihood was never finite; check the training data")
        model.load_state_dict(best["state"])
        model.eval()
        self._model = model
        self._hyper = best["state"]
        self._cache = None
        return FitReport(
            loss=best["loss"], iterations=n_iter, wall_time=timed() - start,
            n_points=int(xn.shape[0]), warm_start=warm,
            message=f"{self.optimizer}, noise={self.noise.tolist()}",
        )

    def _after_fit(self) -> None:
        self._factorize()

    # ------------------------------------------------------------------ exact posterior
    def _factorize(self) -> None:
        """Cache the Cholesky factor ``L (n_out, N, N)`` of ``K + s^2 I`` and ``alpha (n_out, N, 1)``."""
        model = self._model
        x = model.train_inputs[0]
        y = model.train_targets
        with torch.no_grad():
            K = model.covar_module(x, x).to_dense()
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
            alpha = torch.cholesky_solve((y - mean).unsqueeze(-1), L)
        if jitter:
            log.warning("ExactGP: added jitter %.1e to the train covariance", jitter)
        outputscale = model.covar_module.outputscale.detach().reshape(-1)
        self._cache = _prediction_cache(x[0], self.lengthscale, outputscale, mean.reshape(-1), L, alpha, jitter)

    def _cross(self, xs: torch.Tensor) -> torch.Tensor:
        """Cross covariance ``(n_out, n, N)`` between test ``xs (n, d)`` and training inputs."""
        c = self._cache
        return _correlation(self.kernel, xs.unsqueeze(0) / c["lengthscale"], c["z"], c["z_sq"]) * c["outputscale3"]

    def _predict_mean(self, xn: torch.Tensor) -> torch.Tensor:
        """Fast path: ``m + k(x*, X) alpha`` from the cached scaled inputs, in plain torch ops."""
        c = self._cache
        out = []
        for chunk in xn.split(self.chunk_size):
            k0 = _correlation(self.kernel, chunk.unsqueeze(0) / c["lengthscale"], c["z"], c["z_sq"])
            out.append(torch.baddbmm(c["mean3"], k0, c["alpha_scaled"]).squeeze(-1).T)
        return out[0] if len(out) == 1 else torch.cat(out)

    def _posterior(self, xn: torch.Tensor):
        means, variances = [], []
        c = self._cache
        L = c["L"]
        for chunk in xn.split(self.chunk_size):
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
            gen = torch.Generator(device=xn.device).manual_seed(self.seed + 1)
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
        n_out = self._n_outputs
        with torch.no_grad():
            z1 = self._x_norm.transform(torch.as_tensor(x1).to(dtype=self._dtype, device=self._device))
            z2 = self._x_norm.transform(torch.as_tensor(x2).to(dtype=self._dtype, device=self._device))
            return self._model.covar_module(z1.expand(n_out, *z1.shape), z2.expand(n_out, *z2.shape)).to_dense()

    # ------------------------------------------------------------------ state
    def _model_state(self) -> dict[str, Any]:
        return {"hyper": {k: v.detach().cpu().clone() for k, v in self._hyper.items()}}

    def _load_model_state(self, state: dict[str, Any]) -> None:
        xn = self._x_norm.transform(self._x_train)
        un = self._u_norm.transform(self._u_train)
        self._hyper = {k: v.clone() for k, v in state["hyper"].items()}
        self._model = self._build(xn, un, self._hyper)
        self._model.eval()

    def _move(self, device: torch.device) -> None:
        if self._model is not None:
            self._model = self._model.to(device)
            self._model.set_train_data(
                self._model.train_inputs[0].to(device), self._model.train_targets.to(device), strict=False
            )
            self._hyper = {k: v.to(device) for k, v in self._hyper.items()}
            self._factorize()
