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


# --- the default kernel, kernel_matrix and the filters' edge cases (mutation-checked) -------------
def rbf_by_hand(x, lengthscale):
    """exp(-|z_i - z_j|^2 / 2), z = x / (std * lengthscale) per column (population std; 1 where it is 0)."""
    x = np.asarray(x, dtype=np.float64)
    std = x.std(axis=0) if len(x) > 1 else np.ones(x.shape[1])
    std = np.where(std > 1e-12, std, 1.0)
    z = x / (std * lengthscale)
    d2 = ((z[:, None, :] - z[None, :, :]) ** 2).sum(-1)
    return np.exp(-0.5 * d2)


@pytest.mark.parametrize("n, d", [(6, 3), (2, 2), (5, 1), (1, 3)])
def test_default_kernel_by_hand(n, d):
    from approximators.filters import kernel_matrix

    gen = np.random.default_rng(n + d)
    x = gen.normal(size=(n, d)) * np.array([0.2, 3.0, 0.05][:d]) + 1.0
    if d == 3 and n > 1:
        x[:, 2] = 0.7  # a constant column keeps std 1
    for lengthscale in (0.7, 2.5):
        K = kernel_matrix(None, torch.as_tensor(x), lengthscale)
        assert K.dtype == np.float64 and K.shape == (n, n)
        np.testing.assert_allclose(K, rbf_by_hand(x, lengthscale), rtol=1e-12, atol=1e-300)
    # float32 inputs: the kernel is computed in float64 (of the float32 values)
    x32 = torch.as_tensor(x, dtype=torch.float32)
    np.testing.assert_allclose(kernel_matrix(None, x32, 0.7), rbf_by_hand(x32.double().numpy(), 0.7), rtol=1e-12)


class KernelOnly:
    """An object with a kernel_matrix and no is_fitted flag: its kernel is used."""

    def kernel_matrix(self, a, b):
        return 3.0 * rbf(a, b, 0.5)


def test_kernel_matrix_sources():
    from linear_operator import to_linear_operator

    from approximators.filters import kernel_matrix

    x = torch.linspace(0, 2, 5, dtype=torch.float64).reshape(-1, 1)
    # a single kernel is used as it is (no normalisation), an object's kernel_matrix without is_fitted too
    np.testing.assert_allclose(kernel_matrix(lambda a, b: 5.0 * rbf(a, b), x, 1.0), 5.0 * rbf(x, x).numpy())
    np.testing.assert_allclose(kernel_matrix(KernelOnly(), x, 1.0), 3.0 * rbf(x, x, 0.5).numpy())
    # an unfitted GP has no kernel yet: the default kernel
    np.testing.assert_allclose(kernel_matrix(ExactGP(), x, 0.8), rbf_by_hand(x.numpy(), 0.8), rtol=1e-12)
    # a lazy (linear-operator) kernel and a float32 one come back as dense float64
    lazy = kernel_matrix(lambda a, b: to_linear_operator(rbf(a, b)), x, 1.0)
    np.testing.assert_allclose(lazy, rbf(x, x).numpy())
    low = kernel_matrix(lambda a, b: rbf(a, b).float(), x, 1.0)
    assert low.dtype == np.float64
    # a batch of kernels: the mean of the unit-diagonal ones
    batch = lambda a, b: torch.stack([2.0 * rbf(a, b, 1.0), 0.5 * rbf(a, b, 0.3)])  # noqa: E731
    expected = (rbf(x, x, 1.0) + rbf(x, x, 0.3)).numpy() / 2
    np.testing.assert_allclose(kernel_matrix(batch, x, 1.0), expected, rtol=1e-12)
    from torchtraj.errors import ConfigError, ShapeError

    with pytest.raises(ShapeError, match="for 5 points"):
        kernel_matrix(lambda a, b: torch.ones(4, 4), x, 1.0)
    with pytest.raises(ConfigError, match="float"):
        kernel_matrix(2.0, x, 1.0)


@pytest.mark.parametrize("filter_cls", [QRFilter, PivotedCholeskyFilter])
def test_kernel_filters_edge_cases(filter_cls):
    one = torch.tensor([[0.3, 0.1]], dtype=torch.float64)
    assert filter_cls().select(None, one).keep.tolist() == [0]  # a single point is kept
    empty = torch.zeros(0, 2, dtype=torch.float64)
    result = filter_cls().select(None, empty)
    assert result.keep.tolist() == [] and result.n_total == 0
    x = torch.tensor([[0.0], [1.0], [2.0]], dtype=torch.float64)
    # exactly independent columns (identity kernel, R_00 = 1): all kept
    assert filter_cls(tol=1e-9).select(x[:1], x[1:], kernel=lambda a, b: torch.eye(len(a))).keep.tolist() == [0, 1, 2]
    # rank one (every column equal): one column stands for all
    assert filter_cls(tol=1e-9).select(None, x, kernel=lambda a, b: torch.ones(len(a), len(b))).n_total == 1
    # a zero kernel carries no information: one column is kept
    assert filter_cls(tol=1e-9).select(None, x, kernel=lambda a, b: torch.zeros(len(a), len(b))).n_total == 1


def test_qr_rule_is_strict():
    # |R_11| = tol |R_00| exactly: not kept (the rule is |R_kk| > tol |R_00|)
    assert qr_independent_columns(np.diag([1.0, 0.125]), 0.125).tolist() == [0]
    assert qr_independent_columns(np.diag([1.0, 0.125]), 0.124).tolist() == [0, 1]


def test_distance_filter_details():
    from approximators import DistanceFilter, KeepAll
    from approximators.filters import filter_from_config
    from torchtraj.errors import ConfigError

    # the default threshold 0.01: 0.005 away is rejected, 0.02 away kept
    x_train = torch.tensor([[0.0, 0.0]], dtype=torch.float64)
    x_new = torch.tensor([[0.005, 0.0], [0.0, 0.02]], dtype=torch.float64)
    assert DistanceFilter().select(x_train, x_new).keep.tolist() == [0, 2]
    # exactly at the threshold is not "closer than": kept (from training points and from accepted new ones)
    x_new = torch.tensor([[0.5], [1.0], [1.25]], dtype=torch.float64)
    assert DistanceFilter(0.5).select(torch.zeros(1, 1, dtype=torch.float64), x_new).keep.tolist() == [0, 1, 2]
    # float32 inputs work (distances in float64)
    r32 = DistanceFilter(0.1).select(torch.zeros(2, 1), torch.tensor([[0.05], [0.5]]))
    assert r32.keep.tolist() == [0, 1, 3]
    assert KeepAll().select(torch.zeros(1, 1, dtype=torch.float64), x_new).n_offered == 3
    with pytest.raises(ConfigError, match="min_distance"):
        DistanceFilter(-0.1)
    with pytest.raises(ConfigError):
        filter_from_config({"class_path": "approximators.filters.SVDFilter"})  # no such filter
    with pytest.raises(ConfigError, match="class_path"):
        filter_from_config({"init_args": {}})
    with pytest.raises(ConfigError):
        filter_from_config({"class_path": "approximators.filters.NoSuchFilter"})


@pytest.mark.parametrize("filter_cls", [QRFilter, PivotedCholeskyFilter])
def test_kernel_filter_defaults_and_bounds(filter_cls):
    from torchtraj.errors import ConfigError

    # without a kernel: the RBF of lengthscale 1 on standardised inputs (by hand)
    x = torch.linspace(0.0, 1.0, 12, dtype=torch.float64).reshape(-1, 1)
    std = float(x.std(correction=0))

    def by_hand(a, b, ls):
        return torch.exp(-0.5 * torch.cdist(a / (std * ls), b / (std * ls)) ** 2)

    default = filter_cls(tol=1e-6).select(None, x)
    assert torch.equal(default.keep, filter_cls(tol=1e-6).select(None, x, kernel=lambda a, b: by_hand(a, b, 1.0)).keep)
    assert default.n_total != filter_cls(tol=1e-6).select(None, x, kernel=lambda a, b: by_hand(a, b, 2.0)).n_total
    for bad in ({"tol": 1.0}, {"tol": 0.0}, {"default_lengthscale": 0.0}):
        with pytest.raises(ConfigError):
            filter_cls(**bad)
