"""ExactGP(standardize="at_refit"): the standardisation held between hyperparameter refits, so that a fit
that keeps the hyperparameters is a block update of the factor (no conversion, no clamping)."""

from __future__ import annotations

import pytest
import torch

from approximators import ExactGP
from approximators.filters import KeepAll
from approximators.normalization import Standardizer
from approximators.testing import smooth_function
from tests.test_gp_incremental import _data, _rel
from torchtraj.errors import ConfigError


def _same(a: Standardizer, b: Standardizer) -> bool:
    return torch.equal(a.mean, b.mean) and torch.equal(a.std, b.std)


def _posterior_from_scratch(gp: ExactGP, xq: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and variance ``(n, n_out)`` in output units at raw ``xq`` from the GP's hyperparameters and
    standardisation and its training data, by a fresh dense Cholesky in plain torch (RBF kernel)."""
    xs, us = gp.input_standardizer, gp.output_standardizer
    x, u = gp.training_data
    ls, os_ = gp.lengthscale.unsqueeze(1), gp.outputscale.reshape(-1, 1, 1)  # (n_out, 1, d), (n_out, 1, 1)

    def k(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
        d2 = ((a / ls).unsqueeze(2) - (b / ls).unsqueeze(1)).square().sum(-1)
        return os_ * torch.exp(-0.5 * d2)

    z, zq = xs.transform(x), xs.transform(xq)
    L = torch.linalg.cholesky(k(z, z) + gp.noise.reshape(-1, 1, 1) * torch.eye(z.shape[0], dtype=z.dtype))
    m = gp._model.mean_module.constant.detach().reshape(-1, 1)
    alpha = torch.cholesky_solve((us.transform(u).T - m).unsqueeze(-1), L)
    ks = k(zq, z)  # (n_out, n, N)
    mean = m + (ks @ alpha).squeeze(-1)
    var = os_.reshape(-1, 1) - torch.linalg.solve_triangular(L, ks.transpose(-1, -2), upper=False).square().sum(-2)
    return us.inverse(mean.T), us.inverse_variance(var.T.clamp_min(0.0))


@pytest.fixture()
def held():
    """Fitted on 120 points, then 40 points added keeping the hyperparameters and the standardisation."""
    x1, u1 = _data(120, 0)
    gp = ExactGP(max_iter=15, refit_every=3, standardize="at_refit")
    gp.fit(x1, u1)
    before = {"x": gp.input_standardizer, "u": gp.output_standardizer,
              "hyper": {k: v.clone() for k, v in gp._hyper.items()}}
    x2, u2 = _data(40, 1, shift=0.3)
    return gp, gp.add_data(x2, u2, data_filter=KeepAll()), before


def test_held_update_equals_a_factorisation_from_scratch(held):
    gp, report, before = held
    assert report.fit.iterations == 0 and "block update" in report.fit.message and "held" in report.fit.message
    assert gp.n_train == 160
    assert _same(gp.input_standardizer, before["x"]) and _same(gp.output_standardizer, before["u"])
    assert all(torch.equal(gp._hyper[k], v) for k, v in before["hyper"].items())  # used as they are
    xq, _ = _data(300, 2, shift=0.2)
    post = gp.posterior(xq)
    mean, var = _posterior_from_scratch(gp, xq)
    assert _rel(post.mean, mean) < 1e-10 and _rel(post.variance, var) < 1e-10
    assert _rel(gp.predict_mean(xq), mean) < 1e-10
    fresh = gp._full_cache(gp._model)  # and the cache itself: the factor, the scaled inputs, alpha
    for key in ("L", "z", "z_aug_t"):
        assert _rel(gp._cache[key], fresh[key]) < 1e-10, key
    assert _rel(gp._cache["alpha"], fresh["alpha"]) < 1e-8  # (K + s^2 I)^-1 r: a condition number above 1e2


def test_held_standardisation_never_refactorises_between_refits_at_a_bound():
    x1, u1 = _data(100, 10)
    kwargs = {"max_iter": 15, "refit_every": 4, "lengthscale_lower": 3.0, "lengthscale_init": 3.5}
    gp, every = ExactGP(**kwargs, standardize="at_refit"), ExactGP(**kwargs)
    for model in (gp, every):
        model.fit(x1, u1)
    assert bool((gp.lengthscale < 3.0 * (1 + 1e-3)).any())  # a lengthscale sits at its bound
    fitted = gp.input_standardizer, gp.output_standardizer
    for k in range(3):  # wider and wider inputs: every_update's converted lengthscales cross the bound
        x2, u2 = _data(40, 11 + k, shift=0.5 + 0.3 * k)
        report = gp.add_data(x2, u2, KeepAll())
        assert report.fit.iterations == 0 and "block update" in report.fit.message, report.fit.message
        assert _same(gp.input_standardizer, fitted[0]) and _same(gp.output_standardizer, fitted[1])
        if k == 0:
            assert "clamped" in every.add_data(x2, u2, KeepAll()).fit.message
    xq, _ = _data(50, 14, shift=1.0)
    mean, var = _posterior_from_scratch(gp, xq)
    post = gp.posterior(xq)
    assert _rel(post.mean, mean) < 1e-10 and _rel(post.variance, var) < 1e-10

    x2, u2 = _data(40, 15, shift=2.0)  # the fourth fit: the schedule's refit re-standardises on all the data
    report = gp.add_data(x2, u2, KeepAll())
    assert report.fit.iterations > 0 and gp._since_refit == 0 and gp.n_train == 260
    x, u = gp.training_data
    assert _same(gp.input_standardizer, Standardizer.fit(x)) and _same(gp.output_standardizer, Standardizer.fit(u))
    refitted = gp.input_standardizer
    report = gp.add_data(*_data(20, 16, shift=2.0), KeepAll())
    assert "block update" in report.fit.message and _same(gp.input_standardizer, refitted)


def test_likelihood_threshold_refit_re_standardises():
    x1, u1 = _data(100, 5)
    x2, _ = _data(30, 6)
    u_bad = smooth_function(x2) + 3.0 * torch.sin(7 * x2[:, :3])  # a different function: the fit degrades
    gp = ExactGP(max_iter=10, refit_every=10, refit_nll_threshold=0.05, standardize="at_refit")
    gp.fit(x1, u1)
    report = gp.add_data(x2, u_bad, KeepAll())
    assert report.fit.iterations > 0 and gp._since_refit == 0 and not gp._held
    x, u = gp.training_data
    assert _same(gp.input_standardizer, Standardizer.fit(x)) and _same(gp.output_standardizer, Standardizer.fit(u))


def test_save_load_and_resume_keep_the_held_standardisation(held, tmp_path):
    gp, _, before = held
    assert ExactGP().config()["standardize"] == "every_update"
    clone = ExactGP.load(gp.save(tmp_path / "gp.pt"))
    assert clone.config() == gp.config() and clone.standardize == "at_refit" and clone._since_refit == 1
    assert _same(clone.input_standardizer, before["x"]) and _same(clone.output_standardizer, before["u"])
    xq, _ = _data(50, 17)
    assert _rel(clone.predict_mean(xq), gp.predict_mean(xq)) < 1e-10
    x3, u3 = _data(30, 18, shift=-0.3)
    for model in (gp, clone):  # the next update, resumed from the file or not
        report = model.add_data(x3, u3, KeepAll())
        assert report.fit.iterations == 0 and "block update, 2 since the last refit, standardisation held" \
            in report.fit.message
        assert _same(model.input_standardizer, before["x"])
    post, post_clone = gp.posterior(xq), clone.posterior(xq)
    assert _rel(post_clone.mean, post.mean) < 1e-10 and _rel(post_clone.variance, post.variance) < 1e-10


def test_bad_standardize_raises():
    with pytest.raises(ConfigError, match="standardize"):
        ExactGP(standardize="never")
