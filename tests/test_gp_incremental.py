"""Incremental exact-GP updates: kept hyperparameters, block-updated Cholesky factor, refit schedule."""

from __future__ import annotations

import gpytorch
import pytest
import torch

from approximators import ExactGP
from approximators.filters import KeepAll
from approximators.gp import _exact_settings
from approximators.testing import smooth_function
from torchtraj.errors import ConfigError


def _data(n: int, seed: int, shift: float = 0.0):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 6, generator=gen, dtype=torch.float64) * 2 - 1 + shift
    return x, smooth_function(x)


def _rel(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a - b).abs().max() / b.abs().max())


@pytest.fixture()
def updated():
    """A GP fitted on 120 points, then 40 points added keeping the hyperparameters."""
    x1, u1 = _data(120, 0)
    gp = ExactGP(max_iter=15, refit_every=3)
    gp.fit(x1, u1)
    before = {"ls": gp.lengthscale * gp.input_standardizer.std, "os": gp.outputscale * gp.output_standardizer.std ** 2,
              "noise": gp.noise * gp.output_standardizer.std ** 2,
              "mean": gp.output_standardizer.inverse(gp._cache["mean"])}
    x2, u2 = _data(40, 1, shift=0.3)
    report = gp.add_data(x2, u2, data_filter=KeepAll())
    return gp, report, before


def test_block_updated_cholesky_equals_a_fresh_factorisation(updated):
    gp, report, _ = updated
    assert report.fit.iterations == 0 and "block update" in report.fit.message
    assert gp.n_train == 160
    fresh = gp._full_cache(gp._model)
    L = gp._cache["L"]
    assert L.shape == (3, 160, 160)
    assert _rel(L, fresh["L"]) < 1e-10
    assert float(torch.triu(L, diagonal=1).abs().max()) == 0.0
    assert _rel(gp._cache["alpha"], fresh["alpha"]) < 1e-8


def test_predictions_after_an_update_equal_a_full_refactorisation(updated):
    gp, _, _ = updated
    x, _ = _data(300, 2)
    mean, post = gp.predict_mean(x), gp.posterior(x)
    gp._factorize()
    assert _rel(mean, gp.predict_mean(x)) < 1e-10
    post_full = gp.posterior(x)
    assert _rel(post.mean, post_full.mean) < 1e-10
    assert _rel(post.variance, post_full.variance) < 1e-8


def test_kept_hyperparameters_are_unchanged_in_data_units(updated):
    gp, _, before = updated
    assert _rel(gp.lengthscale * gp.input_standardizer.std, before["ls"]) < 1e-12
    assert _rel(gp.outputscale * gp.output_standardizer.std ** 2, before["os"]) < 1e-12
    assert _rel(gp.noise * gp.output_standardizer.std ** 2, before["noise"]) < 1e-12
    assert _rel(gp.output_standardizer.inverse(gp._cache["mean"]), before["mean"]) < 1e-12


def test_kept_fit_reports_gpytorch_marginal_likelihood(updated):
    gp, report, _ = updated
    model = gp._model
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    model.train()
    s1, s2, s3 = _exact_settings()
    with s1, s2, s3, torch.no_grad():
        ref = float(-mll(model(model.train_inputs[0]), model.train_targets).sum())
    model.eval()
    assert report.fit.loss == pytest.approx(ref, rel=1e-9)


def test_refit_schedule_every_third_fit():
    x, u = _data(200, 3)
    gp = ExactGP(max_iter=10, warm_max_iter=5, refit_every=3)
    iterations = [gp.fit(x[:80], u[:80]).iterations]
    for k in range(4):
        rows = slice(80 + 30 * k, 110 + 30 * k)
        iterations.append(gp.add_data(x[rows], u[rows], KeepAll()).fit.iterations)
    kept = [i == 0 for i in iterations]
    assert kept == [False, True, True, False, True]


def test_default_refits_on_every_fit():
    x, u = _data(120, 4)
    gp = ExactGP(max_iter=10, warm_max_iter=5)
    gp.fit(x[:60], u[:60])
    for k in range(2):
        report = gp.add_data(x[60 + 30 * k:90 + 30 * k], u[60 + 30 * k:90 + 30 * k], KeepAll())
        assert report.fit.iterations > 0 and "kept" not in report.fit.message


def test_likelihood_threshold_triggers_a_refit():
    x1, u1 = _data(100, 5)
    x2, _ = _data(30, 6)
    u_bad = smooth_function(x2) + 3.0 * torch.sin(7 * x2[:, :3])  # a different function: the fit degrades
    lenient = ExactGP(max_iter=10, refit_every=10, refit_nll_threshold=1e6)
    strict = ExactGP(max_iter=10, refit_every=10, refit_nll_threshold=0.05)
    for gp in (lenient, strict):
        gp.fit(x1, u1)
    assert lenient.add_data(x2, u_bad, KeepAll()).fit.iterations == 0
    assert strict.add_data(x2, u_bad, KeepAll()).fit.iterations > 0
    assert strict._since_refit == 0


def test_dropped_points_fall_back_to_a_full_refactorisation():
    x, u = _data(150, 7)
    gp = ExactGP(max_iter=10, refit_every=5)
    gp.fit(x[:100], u[:100])
    keep = torch.cat([torch.arange(10, 100), torch.arange(100, 150)])  # the first ten rows dropped
    report = gp.fit(x[keep], u[keep])
    assert report.iterations == 0 and "refactorised" in report.message
    xq, _ = _data(50, 8)
    mean = gp.predict_mean(xq)
    gp._factorize()
    assert _rel(mean, gp.predict_mean(xq)) < 1e-12


def test_state_round_trip_keeps_the_schedule(updated):
    gp, _, _ = updated
    clone = ExactGP.from_state_dict(gp.state_dict())
    assert clone.refit_every == 3 and clone._since_refit == 1
    assert clone._nll_at_refit == pytest.approx(gp._nll_at_refit)
    x, _ = _data(20, 9)
    assert _rel(clone.predict_mean(x), gp.predict_mean(x)) < 1e-10


@pytest.mark.parametrize("kwargs", [{"refit_every": 0}, {"refit_every": 2.5}, {"refit_nll_threshold": -1.0},
                                    {"refit_nll_threshold": float("nan")}])
def test_bad_incremental_configuration_raises(kwargs):
    with pytest.raises(ConfigError):
        ExactGP(**kwargs)


def test_kept_lengthscale_below_its_bound_is_clamped_and_refactorised():
    x1, u1 = _data(100, 10)
    gp = ExactGP(max_iter=15, refit_every=4, lengthscale_lower=0.9)  # the Gamma(3, 6) prior holds it at the bound
    gp.fit(x1, u1)
    x2, u2 = _data(40, 11, shift=1.5)  # wider inputs: the kept lengthscales shrink in standardised units
    report = gp.add_data(x2, u2, KeepAll())
    assert report.fit.iterations == 0 and "clamped" in report.fit.message
    assert bool((gp.lengthscale > 0.9).all())
    xq, _ = _data(30, 12)
    mean = gp.predict_mean(xq)
    gp._factorize()
    assert _rel(mean, gp.predict_mean(xq)) < 1e-12
