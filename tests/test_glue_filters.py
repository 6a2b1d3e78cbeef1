"""Filters and standardisation against answers that do not go through the code under test."""

import numpy as np
import pytest
import torch

from approximators import ExactGP, PivotedCholeskyFilter, QRFilter
from approximators.filters import qr_independent_columns
from approximators.normalization import Standardizer


def rbf(a, b, lengthscale=1.0):
    return torch.exp(-0.5 * torch.cdist(a / lengthscale, b / lengthscale) ** 2)


def points_with_twins():
    """Eight points 3 lengthscales apart plus near-twins of three of them: rank 8 up to ~1e-12."""
    base = torch.arange(8, dtype=torch.float64).reshape(-1, 1) * 3.0
    twins = base[[1, 4, 6]] + 1e-6
    return base, twins


@pytest.mark.parametrize("scale", [1e8, 1.0, 1e-8])
@pytest.mark.parametrize("filter_cls", [QRFilter, PivotedCholeskyFilter])
def test_kernel_filters_are_relative_to_the_largest_pivot(scale, filter_cls):
    """The rule |R_kk| > tol |R_00| (pivots > tol max diag) is scale-free: K and scale * K keep the
    same columns, 8 independent ones out of 11, whether R_00 is 1e8, 1 or 1e-8."""
    base, twins = points_with_twins()
    result = filter_cls(tol=1e-9).select(base, twins, kernel=lambda a, b: scale * rbf(a, b))
    kept = torch.cat([base, twins])[result.keep]
    assert result.n_total == 8
    # each of the 8 sites is represented exactly once (by the original or its twin)
    np.testing.assert_array_equal(np.sort(np.round(kept[:, 0].numpy() / 3.0)), np.arange(8))


def test_qr_rule_by_hand():
    # diag(R) of a diagonal matrix is its diagonal: |R| = (1e6, 1e3, 1e-2, 1e-4) after pivoting.
    # relative rule, tol 1e-9: keep |R_kk| > 1e-3 -> 3 columns (an absolute rule would keep all 4;
    # tol 1e-7 keeps 2 relative to 1e6, all 4 in absolute terms)
    K = np.diag([1e-2, 1e6, 1e-4, 1e3])
    assert qr_independent_columns(K.copy(), 1e-9).tolist() == [1, 3, 0]
    assert qr_independent_columns(K.copy(), 1e-7).tolist() == [1, 3]
    assert qr_independent_columns(np.diag([1e-12, 2e-12]), 0.4).tolist() == [1, 0]  # tiny but equal
    assert qr_independent_columns(np.zeros((3, 3)), 0.5).size == 1  # R_00 = 0: one column stands for all
    assert qr_independent_columns(np.zeros((0, 0)), 0.5).size == 0


def test_standardizer_inverse_variance_is_the_variance_of_the_inverse():
    gen = torch.Generator().manual_seed(0)
    data = torch.randn(50, 3, generator=gen, dtype=torch.float64) * torch.tensor([0.01, 3.0, 250.0]) + 7.0
    norm = Standardizer.fit(data)
    torch.testing.assert_close(norm.std, data.std(0, correction=0))
    z = torch.randn(400, 3, generator=gen, dtype=torch.float64) * torch.tensor([0.5, 1.0, 2.0])
    var_z = z.var(0, correction=0)
    var_u = norm.inverse(z).var(0, correction=0)  # computed from the samples, not from std
    torch.testing.assert_close(norm.inverse_variance(var_z), var_u, rtol=1e-12, atol=0)


def test_gp_variance_scales_with_the_square_of_the_output_scale():
    """Standardisation makes the fit scale-free: outputs times s give a mean times s and a variance
    times s**2 (independently: the GP in standardised units is the same)."""
    gen = torch.Generator().manual_seed(3)
    x = torch.rand(25, 2, generator=gen, dtype=torch.float64) * 2 - 1
    u = torch.stack([torch.sin(3 * x[:, 0]), x[:, 0] * x[:, 1]], 1)
    x_test = torch.rand(7, 2, generator=gen, dtype=torch.float64) * 2 - 1
    s = torch.tensor([1000.0, 0.01], dtype=torch.float64)
    a = ExactGP(max_iter=15)
    a.fit(x, u)
    b = ExactGP(max_iter=15)
    b.fit(x, u * s)
    pa, pb = a.posterior(x_test), b.posterior(x_test)
    torch.testing.assert_close(pb.mean, pa.mean * s, rtol=1e-6, atol=0)
    torch.testing.assert_close(pb.variance, pa.variance * s**2, rtol=1e-6, atol=0)
    assert bool((pa.variance > 0).all())
