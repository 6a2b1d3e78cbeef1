"""Exact GP backend: exact posterior against dense linear algebra, marginal likelihood, warm starts."""

import math

import numpy as np
import pytest
import scipy.linalg
import torch

from approximators import ExactGP, QRFilter
from approximators.testing import make_data
from torchtraj.errors import ConfigError
from torchtraj.systems import DoubleIntegrator


def dense_kernel(a, b, lengthscale, outputscale, kernel):
    """Reference ARD kernel ``(n_out, n_a, n_b)`` written out with torch.cdist."""
    r = torch.stack([torch.cdist(a / ls, b / ls) for ls in lengthscale])
    s = outputscale.reshape(-1, 1, 1)
    if kernel == "rbf":
        return s * torch.exp(-0.5 * r**2)
    if kernel == "matern52":
        return s * (1 + math.sqrt(5) * r + 5.0 / 3.0 * r**2) * torch.exp(-math.sqrt(5) * r)
    raise ValueError(kernel)


def dense_reference(gp, x_test, kernel):
    """Posterior mean/variance (output units) and negative MLL per point from dense torch.linalg solves."""
    xn_std, un_std = gp.input_standardizer, gp.output_standardizer
    x_train, u_train = gp.training_data
    xn, xt = xn_std.transform(x_train), xn_std.transform(x_test)
    yn = un_std.transform(u_train).T  # (n_out, N)
    ls, s2, noise = gp.lengthscale, gp.outputscale, gp.noise
    const = gp._model.mean_module.constant.detach().reshape(-1, 1)
    K = dense_kernel(xn, xn, ls, s2, kernel) + noise.reshape(-1, 1, 1) * torch.eye(xn.shape[0], dtype=xn.dtype)
    Ks = dense_kernel(xn, xt, ls, s2, kernel)  # (n_out, N, n)
    r = (yn - const).unsqueeze(-1)
    mean = const + (Ks.transpose(-1, -2) @ torch.linalg.solve(K, r)).squeeze(-1)
    var = s2.reshape(-1, 1) - (Ks * torch.linalg.solve(K, Ks)).sum(dim=-2)
    L = torch.linalg.cholesky(K)
    nll = 0.5 * (r.transpose(-1, -2) @ torch.cholesky_solve(r, L)).reshape(-1)
    nll = nll + torch.log(torch.diagonal(L, dim1=-2, dim2=-1)).sum(-1) + 0.5 * xn.shape[0] * math.log(2 * math.pi)
    return un_std.inverse(mean.T), un_std.inverse_variance(var.T), float((nll / xn.shape[0]).sum())


@pytest.fixture(scope="module", params=["rbf", "matern52"])
def fitted(request):
    """A GP on 100 points; noise bounded below by 1e-3 so that the reference solve itself is accurate to ~1e-10."""
    x, u = make_data(100, seed=0)
    gp = ExactGP(kernel=request.param, max_iter=40, noise_lower=1e-3, noise_init=1e-2, lengthscale_prior=None)
    report = gp.fit(x, u)
    return gp, report, request.param


def test_posterior_matches_dense_reference(fitted):
    gp, _, kernel = fitted
    x_test = torch.cat([make_data(200, seed=1)[0], 2.5 * make_data(50, seed=2)[0]])
    mean_ref, var_ref, _ = dense_reference(gp, x_test, kernel)
    post = gp.posterior(x_test)
    torch.testing.assert_close(post.mean, mean_ref, rtol=1e-8, atol=1e-8)
    rel = ((post.variance - var_ref).abs() / var_ref.abs()).max()
    assert rel < 1e-8, float(rel)


def test_posterior_exact_at_default_tiny_noise():
    """With the default noise bound (1e-6) K + s^2 I has condition ~1e10, so values agree to what that allows:
    variances to 1e-8 of the prior variance (GPyTorch's fast predictive variances were off by ~45 percent)."""
    x, u = make_data(120, seed=0)
    gp = ExactGP(max_iter=30)
    gp.fit(x, u)
    x_test = torch.cat([make_data(200, seed=1)[0], 2.5 * make_data(50, seed=2)[0]])
    mean_ref, var_ref, _ = dense_reference(gp, x_test, "rbf")
    post = gp.posterior(x_test)
    prior = gp.output_standardizer.inverse_variance(gp.outputscale)
    assert ((post.variance - var_ref).abs() <= 1e-8 * prior).all()
    assert ((post.mean - mean_ref).abs() <= 1e-6 * gp.output_standardizer.std).all()


def test_fit_loss_is_the_exact_negative_marginal_likelihood(fitted):
    gp, report, kernel = fitted
    _, _, nll = dense_reference(gp, gp.training_data[0][:1], kernel)
    assert report.loss == pytest.approx(nll, rel=1e-8, abs=1e-8)


def test_mean_matches_gpytorch_prediction(fitted):
    import gpytorch

    gp, _, _ = fitted
    x_test = make_data(30, seed=3)[0]
    xn = gp.input_standardizer.transform(x_test)
    with torch.no_grad(), gpytorch.settings.max_cholesky_size(10**9), gpytorch.settings.fast_pred_var(False):
        pred = gp._model(xn.expand(3, *xn.shape)).mean.T
    torch.testing.assert_close(gp.posterior(x_test).mean, gp.output_standardizer.inverse(pred), rtol=1e-6, atol=1e-7)


def test_hyperparameters_respect_bounds_and_have_shapes(fitted):
    gp, report, _ = fitted
    assert gp.lengthscale.shape == (3, 6) and gp.outputscale.shape == (3,) and gp.noise.shape == (3,)
    assert (gp.noise >= gp.noise_lower).all()
    assert report.iterations >= 1 and not report.warm_start
    K = gp.kernel_matrix(gp.training_data[0][:20], gp.training_data[0][:20])
    assert K.shape == (3, 20, 20)
    torch.testing.assert_close(K, K.transpose(-1, -2))
    torch.testing.assert_close(torch.diagonal(K, dim1=-2, dim2=-1), gp.outputscale.reshape(-1, 1).expand(3, 20))


def test_chunked_prediction_equals_one_chunk(fitted):
    gp, _, _ = fitted
    x = make_data(100, seed=4)[0]
    big = gp.posterior(x)
    small = ExactGP.from_state_dict({**gp.state_dict(), "config": {**gp.config(), "chunk_size": 7}})
    post = small.posterior(x)
    torch.testing.assert_close(post.mean, big.mean, rtol=1e-10, atol=1e-10)
    torch.testing.assert_close(post.variance, big.variance, rtol=1e-7, atol=1e-12)


def test_joint_samples_have_posterior_moments(fitted):
    gp, _, _ = fitted
    x = 1.8 * make_data(5, seed=5)[0]  # partly outside the data, where the variance is sizeable
    post = gp.posterior(x)
    draws = post.sample(4000)
    se = post.stddev / math.sqrt(4000)
    assert ((draws.mean(0) - post.mean).abs() <= 5 * se + 1e-9).all()
    torch.testing.assert_close(draws.var(0), post.variance, rtol=0.15, atol=1e-8)


@pytest.mark.parametrize("optimizer", ["lbfgs", "adam"])
def test_optimisers_increase_the_marginal_likelihood(optimizer):
    x, u = make_data(80, seed=6)
    one = ExactGP(optimizer=optimizer, max_iter=1, lr=0.05).fit(x, u)
    many = ExactGP(optimizer=optimizer, max_iter=60, lr=0.05).fit(x, u)
    assert many.loss < one.loss - 0.5


def test_warm_start_refit_is_cheap_and_as_good_as_cold():
    x, u = make_data(130, seed=7)
    gp = ExactGP(max_iter=40, warm_max_iter=10)
    gp.fit(x[:100], u[:100])
    warm = gp.fit(x, u)
    cold = ExactGP(max_iter=40).fit(x, u)
    assert warm.warm_start and warm.iterations <= 10
    assert warm.loss <= cold.loss + 0.02 * abs(cold.loss)


def test_add_data_uses_qr_filter_with_current_kernel():
    x, u = make_data(60, seed=8)
    gp = ExactGP(max_iter=30, data_filter=QRFilter(tol=1e-9))
    gp.fit(x, u)
    dup = x[:10] + 1e-12
    report = gp.add_data(dup, u[:10])
    assert report.filter.n_offered == 10
    # the 60 points are independent; each near-duplicate kept replaces its twin: no column is added
    assert report.filter.n_total == gp.n_train == 60
    assert report.filter.n_kept == report.filter.n_dropped_train
    kept, _ = gp.training_data
    sites = torch.cdist(kept, x).argmin(1)
    assert sorted(sites.tolist()) == list(range(60))  # every original site once, by itself or its twin
    x_new, u_new = make_data(10, seed=9)
    report = gp.add_data(3.0 + x_new, u_new)  # far away: independent
    assert report.filter.n_kept == 10
    assert "10 points offered, 10 kept" in report.filter.summary()


def test_learns_double_integrator_lqr_feedback():
    """Closed form: the LQR law u = -K x of the double integrator (scipy Riccati solution)."""
    system = DoubleIntegrator()
    A, B = system.linearize(np.zeros(system.n_x), np.zeros(system.n_u))
    Q, R = np.eye(system.n_x), np.eye(system.n_u)
    P = scipy.linalg.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ P)
    gen = torch.Generator().manual_seed(0)
    x = torch.rand(60, system.n_x, generator=gen, dtype=torch.float64) * 2 - 1
    u = -x @ torch.as_tensor(K.T)
    gp = ExactGP(max_iter=40, lengthscale_prior=None)  # a linear law wants long lengthscales: plain ML
    gp.fit(x, u)
    x_test = torch.rand(100, system.n_x, generator=gen, dtype=torch.float64) * 1.6 - 0.8
    torch.testing.assert_close(gp.predict_mean(x_test), -x_test @ torch.as_tensor(K.T), rtol=0, atol=1e-4)


def test_bad_configuration_raises():
    with pytest.raises(ConfigError):
        ExactGP(kernel="cosine")
    with pytest.raises(ConfigError):
        ExactGP(optimizer="sgd")
    with pytest.raises(ConfigError):
        ExactGP(noise_lower=1e-3, noise_init=1e-4)
    with pytest.raises(ConfigError):
        ExactGP(dtype="float16")
    with pytest.raises(ConfigError):
        ExactGP(max_iter=0)


def test_lengthscale_prior_keeps_hyperparameters_of_trajectory_data_sane():
    """Data on one curve (a trajectory) leave ARD lengthscales unidentified: plain maximum likelihood
    lets some collapse or diverge, the default Gamma prior keeps them moderate."""
    s = torch.linspace(0, 1, 40, dtype=torch.float64)[:, None]
    x = torch.cat([s, s**2, torch.sin(3 * s), s**3, torch.cos(2 * s), s * (1 - s)], 1)
    u = torch.cat([torch.tanh(8 * (s - 0.5)), torch.sin(4 * s), s], 1)
    plain = ExactGP(lengthscale_prior=None, lengthscale_lower=0.0)
    plain.fit(x, u)
    regular = ExactGP()
    regular.fit(x, u)
    ls_plain, ls_regular = plain.lengthscale, regular.lengthscale
    # plain ML drifts along the unidentified directions (how far depends on where L-BFGS stops:
    # GPyTorch's objective 1.5e3 after 100 iterations, the dense one 4e2 after 74); the prior holds them
    assert float(ls_plain.max() / ls_plain.min()) > 1e2
    assert float(ls_regular.max() / ls_regular.min()) < 10
    assert float(ls_regular.min()) >= regular.lengthscale_lower
