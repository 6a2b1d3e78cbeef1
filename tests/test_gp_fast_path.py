"""The exact GP's fast prediction path against GPyTorch's own kernel objects (the reference).

The fast path computes the cross kernel from cached scaled training inputs in plain torch
(``approximators.gp._correlation``); the reference evaluates the fitted ``covar_module``
and solves with the same cached Cholesky factor and ``alpha``.
"""

from __future__ import annotations

import pytest
import torch

from approximators import ExactGP
from approximators.testing import smooth_function

KERNELS = ("rbf", "matern12", "matern32", "matern52")


def _data(n: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 6, generator=gen, dtype=torch.float64) * 2 - 1
    return x, smooth_function(x)


@pytest.fixture(scope="module", params=KERNELS)
def fitted(request):
    x, u = _data(150, 0)
    gp = ExactGP(kernel=request.param, max_iter=15)
    gp.fit(x, u)
    return gp


def _reference(gp: ExactGP, x: torch.Tensor):
    """Mean and variance through GPyTorch's ``covar_module`` (raw units)."""
    c = gp._cache
    n_out = gp.n_outputs
    xn = gp.input_standardizer.transform(x)
    with torch.no_grad():
        ks = gp._model.covar_module(xn.expand(n_out, *xn.shape), c["x"].expand(n_out, *c["x"].shape)).to_dense()
        mean = (ks @ c["alpha"]).squeeze(-1).T + c["mean"]
        v = torch.linalg.solve_triangular(c["L"], ks.transpose(-1, -2), upper=False)
        var = (c["outputscale"].reshape(-1, 1) - v.square().sum(-2)).T.clamp_min(0.0)
    norm = gp.output_standardizer
    return norm.inverse(mean), norm.inverse_variance(var)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


@pytest.mark.parametrize("batch", [1, 300])
def test_fast_mean_and_variance_equal_gpytorch_kernel_path(fitted, batch):
    x, _ = _data(batch, 1)
    mean_ref, var_ref = _reference(fitted, x)
    assert _rel(fitted.predict_mean(x), mean_ref) < 1e-10
    post = fitted.posterior(x)
    assert _rel(post.mean, mean_ref) < 1e-10
    assert _rel(post.variance, var_ref) < 1e-9


def test_fast_kernel_equals_kernel_matrix(fitted):
    x, _ = _data(40, 2)
    xn = fitted.input_standardizer.transform(x)
    with torch.no_grad():
        fast = fitted._cross(xn)
    ref = fitted.kernel_matrix(x, fitted.training_data[0])
    assert fast.shape == ref.shape == (3, 40, fitted.n_train)
    assert _rel(fast, ref) < 1e-12


def test_fast_mean_at_a_training_point_is_close_to_its_target():
    """Interpolation at tiny noise: a check of the fast path that does not use GPyTorch at all."""
    x, u = _data(60, 3)
    gp = ExactGP(max_iter=30, noise_init=1e-5, noise_lower=1e-8)
    gp.fit(x, u)
    err = (gp.predict_mean(x) - u).abs().max() / u.abs().max()
    assert float(err) < 1e-2


def test_fast_mean_is_differentiable_and_matches_finite_differences(fitted):
    x, _ = _data(3, 4)
    x = x.requires_grad_(True)
    mean = fitted.predict_mean(x, grad=True)
    (grad,) = torch.autograd.grad(mean[:, 0].sum(), x)
    eps = 1e-6
    for j in range(6):
        dx = torch.zeros_like(x)
        dx[:, j] = eps
        with torch.no_grad():
            fd = (fitted.predict_mean(x + dx)[:, 0] - fitted.predict_mean(x - dx)[:, 0]) / (2 * eps)
        assert torch.allclose(grad[:, j], fd, rtol=1e-4, atol=1e-6 * float(grad.abs().max()))


def test_fast_path_keeps_no_graph_by_default(fitted):
    x, _ = _data(5, 5)
    assert not fitted.predict_mean(x.requires_grad_(True)).requires_grad
