"""The exact GP's training objective in plain torch: a batched dense Cholesky, no GPyTorch objects.

:func:`dense_objective` computes what ``-ExactMarginalLogLikelihood(...)(model(x), y).sum()``
computes for :class:`approximators.gp.ExactGP`'s batch model (ARD RBF or Matern kernel with an
output scale, constant mean, Gaussian noise, an optional Gamma prior on the lengthscales), from
the same raw (unconstrained) parameters, so that an optimiser stepping on those parameters takes
the same path as with GPyTorch: value and gradient agree with GPyTorch's to round-off
(``tests/test_gp_mll.py``).  It is several times cheaper per evaluation than GPyTorch's generic
path (one kernel matrix, one Cholesky factor and one triangular solve per output, autograd
through them; ``bench/gp_refit.py``).

Parametrisation (GPyTorch's defaults): ``lengthscale = softplus(raw) + lengthscale_lower``,
``outputscale = softplus(raw)``, ``noise = softplus(raw) + noise_lower``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch.nn.functional import softplus

#: names of the model's raw parameters in a GPyTorch state dict of ``approximators.gp._BatchGPModel``
RAW_NAMES = {
    "mean": "mean_module.raw_constant",
    "outputscale": "covar_module.raw_outputscale",
    "lengthscale": "covar_module.base_kernel.raw_lengthscale",
    "noise": "likelihood.noise_covar.raw_noise",
}


@dataclass(frozen=True)
class Bounds:
    """Lower bounds of the constrained parameters and the lengthscale prior (``None``: no prior)."""

    lengthscale_lower: float
    noise_lower: float
    lengthscale_prior: tuple[float, float] | None


def bounds_of(model, lengthscale_prior: tuple[float, float] | None) -> Bounds:
    """The lower bounds a GPyTorch batch model's constraints hold (GPyTorch keeps them as buffers made
    in float32, so 0.05 is 0.0500000007...: taken from the model, the objectives agree to round-off)."""
    kernel = model.covar_module.base_kernel
    ls = getattr(kernel.raw_lengthscale_constraint, "lower_bound", None)
    noise = model.likelihood.noise_covar.raw_noise_constraint.lower_bound
    return Bounds(0.0 if ls is None else float(ls.reshape(-1)[0]), float(noise.reshape(-1)[0]), lengthscale_prior)


def squared_distances(z1: torch.Tensor, z2: torch.Tensor | None = None) -> torch.Tensor:
    """``|z1_i - z2_j|^2`` ``(B, N1, N2)`` for ``z1 (B, N1, d)``, ``z2 (B, N2, d)``, by the expansion
    ``|a|^2 + |b|^2 - 2 a.b`` after centring both on ``z1``'s mean (as GPyTorch does), clamped at 0.
    Without ``z2`` the distances of ``z1`` to itself, with an exact zero diagonal (the expansion leaves
    round-off there, which a Matern-1/2 kernel would turn into ``sqrt(eps)``)."""
    symmetric = z2 is None
    centre = z1.mean(-2, keepdim=True)
    a = z1 - centre
    b = a if symmetric else z2 - centre
    sq = a.square().sum(-1, keepdim=True) + b.square().sum(-1).unsqueeze(-2) - 2.0 * (a @ b.transpose(-1, -2))
    sq = sq.clamp_min(0.0)
    if symmetric:
        sq.diagonal(dim1=-2, dim2=-1).zero_()
    return sq


def correlation(kernel: str, sq: torch.Tensor) -> torch.Tensor:
    """Unit-scale kernel from squared scaled distances ``sq`` (any shape): RBF or Matern (GPyTorch's formulas)."""
    if kernel == "rbf":
        return torch.exp(-0.5 * sq)
    nu = {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}[kernel]
    r = sq.clamp_min(1e-30).sqrt()
    e = torch.exp(-math.sqrt(2 * nu) * r)
    if nu == 0.5:
        return e
    if nu == 1.5:
        return (1.0 + math.sqrt(3.0) * r) * e
    return (1.0 + math.sqrt(5.0) * r + 5.0 / 3.0 * r**2) * e


def constrained(raw: dict[str, torch.Tensor], bounds: Bounds) -> dict[str, torch.Tensor]:
    """Raw parameters -> ``mean (B,)``, ``outputscale (B,)``, ``lengthscale (B, d)``, ``noise (B,)``."""
    n_out = raw["outputscale"].shape[0]
    return {
        "mean": raw["mean"].reshape(n_out),
        "outputscale": softplus(raw["outputscale"]).reshape(n_out),
        "lengthscale": (softplus(raw["lengthscale"]) + bounds.lengthscale_lower).reshape(n_out, -1),
        "noise": (softplus(raw["noise"]) + bounds.noise_lower).reshape(n_out),
    }


def _matern_nu(kernel: str) -> float | None:
    return None if kernel == "rbf" else {"matern12": 0.5, "matern32": 1.5, "matern52": 2.5}[kernel]


def _scaled_inputs(x: torch.Tensor, lengthscale: torch.Tensor) -> torch.Tensor:
    """``(B, N, d)``: ``x (N, d)`` centred on its mean (as GPyTorch does) and divided by ``lengthscale (B, d)``."""
    return (x - x.mean(0)).unsqueeze(0) / lengthscale.unsqueeze(1)


def _radial_weight(kernel: str, sq: torch.Tensor, corr: torch.Tensor) -> torch.Tensor:
    """``-k'(r) / r`` of the unit kernel at ``r = sqrt(sq)`` (0 where ``r = 0`` for Matern 1/2, whose
    gradient term vanishes there): ``dk / d ell_j = -k'(r) / r * dz_j^2 / ell_j``."""
    if kernel == "rbf":
        return corr
    r = sq.clamp_min(1e-30).sqrt()
    if kernel == "matern12":
        return torch.where(sq > 1e-30, corr / r, torch.zeros_like(r))
    if kernel == "matern32":
        return 3.0 * torch.exp(-math.sqrt(3.0) * r)
    return 5.0 / 3.0 * (1.0 + math.sqrt(5.0) * r) * torch.exp(-math.sqrt(5.0) * r)


class _ExactNLL(torch.autograd.Function):
    """``nll (B,)`` of ``y (B, N)`` under ``N(m, s k(x, x) + sigma^2 I)`` with the analytic gradient
    ``d nll / d theta = tr((K^-1 - a a^T) dK / d theta) / 2``, ``a = K^-1 (y - m)``, w.r.t. the mean,
    output scale, lengthscales and noise (one Cholesky factor and its inverse per output)."""

    @staticmethod
    def forward(ctx, x, y, mean, outputscale, lengthscale, noise, kernel):  # noqa: D102
        n = x.shape[0]
        z = _scaled_inputs(x, lengthscale)
        sq = squared_distances(z)
        corr = correlation(kernel, sq)
        Kn = outputscale.reshape(-1, 1, 1) * corr + torch.diag_embed(noise.unsqueeze(-1).expand(-1, n))
        L = torch.linalg.cholesky(Kn)
        r = (y - mean.unsqueeze(-1)).unsqueeze(-1)
        w = torch.linalg.solve_triangular(L, r, upper=False)
        alpha = torch.linalg.solve_triangular(L.transpose(-1, -2), w, upper=True)  # (B, N, 1)
        logdet = 2.0 * torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1)
        nll = 0.5 * (w.square().sum((-2, -1)) + logdet + n * math.log(2.0 * math.pi))
        ctx.kernel = kernel
        ctx.save_for_backward(z, sq, corr, L, alpha, outputscale, lengthscale)
        return nll

    @staticmethod
    def backward(ctx, grad_nll):  # noqa: D102
        z, sq, corr, L, alpha, outputscale, lengthscale = ctx.saved_tensors
        W = torch.cholesky_inverse(L) - alpha @ alpha.transpose(-1, -2)  # 2 d nll / d Kn, (B, N, N)
        g = grad_nll.reshape(-1, 1)  # (B, 1)
        d_noise = 0.5 * torch.diagonal(W, dim1=-2, dim2=-1).sum(-1)
        d_outputscale = 0.5 * (W * corr).sum((-2, -1))
        d_mean = -alpha.squeeze(-1).sum(-1)
        # sum_ii' M_ii' (z_ij - z_i'j)^2 = 2 sum_i z_ij^2 (M 1)_i - 2 z_j^T M z_j for symmetric M
        M = W * _radial_weight(ctx.kernel, sq, corr) * outputscale.reshape(-1, 1, 1)
        quad = (2.0 * (z.square() * M.sum(-1, keepdim=True)).sum(-2) - 2.0 * (z * (M @ z)).sum(-2))  # (B, d)
        d_lengthscale = 0.5 * quad / lengthscale
        return (None, None, g.squeeze(-1) * d_mean, g.squeeze(-1) * d_outputscale, g * d_lengthscale,
                g.squeeze(-1) * d_noise, None)


def dense_objective(raw: dict[str, torch.Tensor], x: torch.Tensor, y: torch.Tensor, kernel: str,
                    bounds: Bounds) -> torch.Tensor:
    """GPyTorch's training loss ``-sum_b mll_b`` for inputs ``x (N, d)``, targets ``y (B, N)``.

    ``mll_b = (log N(y_b | m_b, K_b + s_b^2 I) + log p(lengthscales_b)) / N`` (each batch member
    with the log prior of its own lengthscales); ``raw`` holds the raw parameters by the keys of
    :data:`RAW_NAMES`.  Returns a scalar with autograd through ``raw`` (an analytic gradient for
    the likelihood, autograd for the constraints and the prior).
    """
    p = constrained(raw, bounds)
    n = x.shape[0]
    loss = _ExactNLL.apply(x, y, p["mean"], p["outputscale"], p["lengthscale"], p["noise"], kernel).sum()
    if bounds.lengthscale_prior is not None:
        concentration, rate = bounds.lengthscale_prior
        prior = torch.distributions.Gamma(torch.as_tensor(concentration, dtype=x.dtype, device=x.device),
                                          torch.as_tensor(rate, dtype=x.dtype, device=x.device))
        loss = loss - prior.log_prob(p["lengthscale"]).sum()
    return loss / n


def raw_from_state(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The raw parameters of a GPyTorch state dict, as fresh leaf tensors that require grad."""
    return {key: state[name].detach().clone().requires_grad_(True) for key, name in RAW_NAMES.items()}


def state_from_raw(state: dict[str, torch.Tensor], raw: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """A copy of the GPyTorch state dict ``state`` with its raw parameters replaced by ``raw``'s values."""
    out = {k: v.detach().clone() for k, v in state.items()}
    for key, name in RAW_NAMES.items():
        out[name] = raw[key].detach().clone().reshape(out[name].shape)
    return out
