"""Training-data filters: eq. 10 distance threshold, pivoted QR and pivoted Cholesky on kernel columns."""

import numpy as np
import pytest
import torch

from approximators import (
    DistanceFilter,
    ExactGP,
    KeepAll,
    MCDropoutMLP,
    PivotedCholeskyFilter,
    QRFilter,
)
from approximators.filters import filter_from_config, kernel_matrix, rbf_default_kernel
from approximators.testing import make_data
from torchtraj.errors import ConfigError, ShapeError

KERNEL_FILTERS = [QRFilter, PivotedCholeskyFilter]


def rbf(lengthscale):
    def k(a, b):
        return torch.exp(-0.5 * torch.cdist(a / lengthscale, b / lengthscale) ** 2)

    return k


def test_distance_filter_implements_eq_10():
    x_train = torch.tensor([[0.0], [1.0]], dtype=torch.float64)
    x_new = torch.tensor([[0.05], [0.5], [0.52], [2.0], [1.0999]], dtype=torch.float64)
    result = DistanceFilter(min_distance=0.1).select(x_train, x_new)
    # 0.05 is within 0.1 of 0; 0.52 within 0.1 of the accepted 0.5; 1.0999 within 0.1 of 1
    assert result.keep.tolist() == [0, 1, 3, 5]
    assert (result.n_offered, result.n_kept, result.n_dropped_train) == (5, 2, 0)
    assert result.summary() == "5 points offered, 2 kept"


def test_distance_filter_without_training_data_and_zero_threshold():
    x_new = torch.tensor([[0.0, 0.0], [0.0, 0.0], [3.0, 4.0]], dtype=torch.float64)
    assert DistanceFilter(min_distance=4.9).select(None, x_new).keep.tolist() == [0, 2]
    assert DistanceFilter(min_distance=0.0).select(None, x_new).keep.tolist() == [0, 1, 2]


def test_keep_all_keeps_everything():
    x, _ = make_data(7, seed=0)
    result = KeepAll().select(x[:4], x[4:])
    assert result.keep.tolist() == list(range(7)) and result.n_kept == 3


@pytest.mark.parametrize("filter_cls", KERNEL_FILTERS)
def test_kernel_filters_remove_exact_and_near_duplicates(filter_cls):
    gen = torch.Generator().manual_seed(0)
    x_train = torch.rand(20, 3, generator=gen, dtype=torch.float64) * 6.0  # well separated for lengthscale 0.3
    dup = x_train[[1, 5, 9]]
    near = x_train[[2, 7]] + 1e-7
    fresh = torch.tensor([[10.0, 10.0, 10.0], [-4.0, 2.0, 1.0]], dtype=torch.float64)
    x_new = torch.cat([dup, near, fresh])
    result = filter_cls(tol=1e-9).select(x_train, x_new, kernel=rbf(0.3))
    kept = torch.cat([x_train, x_new])[result.keep]
    assert result.keep.numel() == 22  # 20 distinct originals (or their twins) + 2 fresh points
    assert result.n_offered == 7
    assert torch.cdist(kept, kept).add(torch.eye(22, dtype=kept.dtype)).min() > 1e-3  # no (near-)twins left
    assert {25, 26} <= set(result.keep.tolist())  # the fresh points survive


@pytest.mark.parametrize("filter_cls", KERNEL_FILTERS)
def test_kernel_filters_keep_independent_points(filter_cls):
    grid = torch.stack(torch.meshgrid(*[torch.arange(4.0, dtype=torch.float64)] * 2, indexing="ij"), -1)
    x = grid.reshape(-1, 2) * 3.0  # spacing of 3 lengthscales: K is close to the identity
    result = filter_cls(tol=1e-9).select(x[:10], x[10:], kernel=rbf(1.0))
    assert result.keep.tolist() == list(range(16))


@pytest.mark.parametrize("filter_cls", KERNEL_FILTERS)
def test_kept_kernel_matrix_is_well_conditioned(filter_cls):
    gen = torch.Generator().manual_seed(1)
    x = torch.rand(300, 2, generator=gen, dtype=torch.float64)  # dense in 2-D: K is numerically singular
    k = rbf(0.5)
    tol = 1e-8
    result = filter_cls(tol=tol).select(x[:200], x[200:], kernel=k)
    cond_all = np.linalg.cond(k(x, x).numpy())
    kept = x[result.keep]
    cond_kept = np.linalg.cond(k(kept, kept).numpy())
    assert cond_all > 1e15
    assert cond_kept < 1e3 / tol, cond_kept
    assert 10 < result.n_total < 300


def test_tolerance_controls_how_many_points_survive():
    x, _ = make_data(400, seed=2)
    counts = [QRFilter(tol=t).select(x[:300], x[300:], kernel=rbf(5.0)).n_total for t in (1e-4, 1e-7, 1e-10)]
    assert counts[0] < counts[1] < counts[2] <= 400


def test_qr_and_pivoted_cholesky_agree_roughly():
    x, _ = make_data(300, seed=3)
    k = rbf(1.2)
    n_qr = QRFilter(tol=1e-8).select(x[:250], x[250:], kernel=k).n_total
    n_pc = PivotedCholeskyFilter(tol=1e-8).select(x[:250], x[250:], kernel=k).n_total
    assert 0.5 < n_pc / n_qr < 2.0


def test_qr_filter_may_drop_earlier_points_and_reports_it():
    x = torch.tensor([[0.0], [1e-9], [5.0]], dtype=torch.float64)
    result = QRFilter(tol=1e-9).select(x[:2], x[2:], kernel=rbf(1.0))
    assert result.n_total == 2 and result.n_kept == 1 and result.n_dropped_train == 1
    assert result.summary() == "1 points offered, 1 kept, 1 earlier points dropped"


def test_qr_filter_uses_the_gp_kernel():
    x, _ = make_data(80, seed=4)
    u = torch.stack([torch.sin(2 * x[:, 0]), x[:, 1] ** 2, x[:, 0] * x[:, 1]], dim=1)  # only x0, x1 matter
    gp = ExactGP(max_iter=30, lengthscale_prior=None)  # plain ML: irrelevant inputs get long lengthscales
    gp.fit(x, u)
    x_new, _ = make_data(40, seed=5)
    with_gp = QRFilter(tol=1e-9).select(x, x_new, kernel=gp)
    x_all = torch.cat([x, x_new])
    K = gp.kernel_matrix(x_all, x_all)
    combined = (K / K.diagonal(dim1=-2, dim2=-1).amax(-1).reshape(-1, 1, 1)).mean(0)
    explicit = QRFilter(tol=1e-9).select(x, x_new, kernel=lambda a, b: combined)
    assert torch.equal(with_gp.keep, explicit.keep)
    # the fitted kernels ignore x2..x5 (long lengthscales): the points are effectively 2-D and many are
    # dependent, whereas the default kernel on all six inputs keeps every point
    default = QRFilter(tol=1e-9).select(x, x_new)
    assert with_gp.n_total < 0.8 * default.n_total and default.n_total == 120


def test_default_kernel_for_backends_without_one():
    x, _ = make_data(50, seed=6)
    mlp = MCDropoutMLP()  # unfitted, no kernel either way
    K = kernel_matrix(mlp, x, default_lengthscale=1.0)
    ref = rbf_default_kernel(x, 1.0)(x, x).numpy()
    np.testing.assert_allclose(K, ref, rtol=0, atol=0)
    np.testing.assert_allclose(np.diag(K), 1.0)
    assert torch.equal(QRFilter().select(x[:30], x[30:], kernel=mlp).keep, QRFilter().select(x[:30], x[30:]).keep)


def test_bad_input_and_config():
    x, _ = make_data(10, seed=7)
    with pytest.raises(ShapeError):
        QRFilter().select(x[:5], x[5:, :4])
    with pytest.raises(ShapeError):
        DistanceFilter().select(None, x[0])
    with pytest.raises(ShapeError):
        QRFilter().select(x[:5], x[5:], kernel=lambda a, b: torch.ones(3, 3))
    with pytest.raises(ConfigError):
        QRFilter(tol=0.0)
    with pytest.raises(ConfigError):
        PivotedCholeskyFilter(tol=2.0)
    with pytest.raises(ConfigError):
        DistanceFilter(min_distance=-1.0)
    with pytest.raises(ConfigError):
        filter_from_config({"class_path": "approximators.filters.SVDFilter"})
    with pytest.raises(ConfigError):
        QRFilter().select(x[:5], x[5:], kernel=3.0)


@pytest.mark.parametrize("flt", [KeepAll(), DistanceFilter(0.2), QRFilter(1e-7, 0.5), PivotedCholeskyFilter(1e-6)])
def test_config_round_trip(flt):
    again = filter_from_config(flt.to_config())
    assert type(again) is type(flt) and again.init_args() == flt.init_args()
