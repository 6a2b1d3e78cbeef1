"""The exact GP's plain-torch training objective against GPyTorch's, and the refit levers built on it."""

from __future__ import annotations

import gpytorch
import pytest
import torch

from approximators import ExactGP, gp_mll
from approximators.gp import _exact_settings
from torchtraj.errors import ConfigError


def _data(n: int = 120, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(n, 4, generator=g, dtype=torch.float64)
    u = torch.stack([torch.sin(x[:, 0]) + 0.1 * x[:, 1], torch.tanh(2 * x[:, 2] - x[:, 3])], -1)
    return x, u + 0.01 * torch.randn(n, 2, generator=g, dtype=torch.float64)


def _perturbed_model(gp: ExactGP, x, y, seed: int, noise: float = 1e-2):
    """A batch model with well-conditioned hyperparameters away from their initial values
    (lengthscales in [0.8, 1.6], output scales about 1.3, the given noise)."""
    model = gp._build(x, y, None)
    g = torch.Generator().manual_seed(seed)
    n_out, d = y.shape[1], x.shape[1]
    model.covar_module.base_kernel.lengthscale = 0.8 + 0.8 * torch.rand(n_out, 1, d, generator=g, dtype=x.dtype)
    model.covar_module.outputscale = 1.3 + 0.1 * torch.rand(n_out, generator=g, dtype=x.dtype)
    model.likelihood.noise = torch.full((n_out, 1), noise, dtype=x.dtype)
    with torch.no_grad():
        model.mean_module.constant.copy_(0.1 * torch.randn(model.mean_module.constant.shape, generator=g,
                                                          dtype=x.dtype))
    return model


@pytest.mark.parametrize("kernel", ["rbf", "matern12", "matern32", "matern52"])
@pytest.mark.parametrize("lower,prior", [(0.0, None), (0.05, (3.0, 6.0)), (0.5, (2.0, 1.0))])
def test_dense_objective_equals_gpytorch_value_and_gradient(kernel, lower, prior):
    x, u = _data()
    y = u.T.contiguous()
    gp = ExactGP(kernel=kernel, lengthscale_lower=lower, lengthscale_prior=prior)
    model = _perturbed_model(gp, x, u, seed=3)
    model.train()
    mll = gpytorch.mlls.ExactMarginalLogLikelihood(model.likelihood, model)
    s1, s2, s3 = _exact_settings()
    with s1, s2, s3:
        reference = -mll(model(model.train_inputs[0]), model.train_targets).sum()
    reference.backward()
    raw = gp_mll.raw_from_state(model.state_dict())
    bounds = gp_mll.bounds_of(model, prior)
    assert bounds.lengthscale_lower == pytest.approx(lower, abs=1e-8)  # GPyTorch's float32 buffer
    value = gp_mll.dense_objective(raw, x, y, kernel, bounds)
    value.backward()
    # Matern 1/2 alone: GPyTorch's training kernel keeps the distance expansion's round-off on its
    # diagonal (|z_i - z_i| ~ sqrt(eps) ~ 1e-8, a kink of exp(-r)), the dense one an exact zero
    tol = 1e-8 if kernel == "matern12" else 1e-10
    assert float(value) == pytest.approx(float(reference), abs=tol, rel=0)
    named = dict(model.named_parameters())
    for key, name in gp_mll.RAW_NAMES.items():
        torch.testing.assert_close(raw[key].grad.reshape(named[name].grad.shape), named[name].grad,
                                   rtol=0, atol=tol)


@pytest.mark.parametrize("kernel", ["rbf", "matern12", "matern32", "matern52"])
def test_dense_objective_gradient_matches_finite_differences(kernel):
    x, u = _data(30)
    gp = ExactGP(kernel=kernel, lengthscale_lower=0.05)
    raw = gp_mll.raw_from_state(_perturbed_model(gp, x, u, seed=1, noise=0.05).state_dict())
    bounds = gp_mll.Bounds(0.05, gp.noise_lower, (3.0, 6.0))
    keys = list(raw)

    def f(*values):
        return gp_mll.dense_objective(dict(zip(keys, values)), x, u.T.contiguous(), kernel, bounds)

    assert torch.autograd.gradcheck(f, tuple(raw[k] for k in keys), eps=1e-6, atol=1e-6)


def test_state_round_trip_keeps_the_gpytorch_state():
    x, u = _data(30)
    state = _perturbed_model(ExactGP(), x, u, seed=2).state_dict()
    raw = gp_mll.raw_from_state(state)
    back = gp_mll.state_from_raw(state, raw)
    assert set(back) == set(state)
    for k in state:
        assert torch.equal(back[k], state[k])


def test_dense_fit_follows_the_gpytorch_fit():
    x, u = _data(150)
    dense = ExactGP(lengthscale_lower=0.05, mll="dense")
    ref = ExactGP(lengthscale_lower=0.05, mll="gpytorch")
    r_dense, r_ref = dense.fit(x, u), ref.fit(x, u)
    assert r_dense.loss == pytest.approx(r_ref.loss, abs=1e-6)
    torch.testing.assert_close(dense.lengthscale, ref.lengthscale, rtol=1e-4, atol=1e-6)
    xs = torch.randn(50, 4, dtype=torch.float64)
    torch.testing.assert_close(dense.predict_mean(xs), ref.predict_mean(xs), rtol=0, atol=1e-5)
    assert dense.last_refit["mll"] == "dense" and dense.last_refit["evaluations"] >= r_dense.iterations


def test_hyper_points_fits_on_a_seeded_subset_and_predicts_with_all_points():
    x, u = _data(300)
    gp = ExactGP(lengthscale_lower=0.05, hyper_points=100, seed=7)
    gp.fit(x, u)
    assert gp.last_refit["hyper_points"] == 100 and gp.last_refit["n_points"] == 300
    assert gp.n_train == 300 and gp._cache["L"].shape[-1] == 300
    # the same subset and result for the same seed, another subset for another seed
    again = ExactGP(lengthscale_lower=0.05, hyper_points=100, seed=7)
    again.fit(x, u)
    assert torch.equal(gp.lengthscale, again.lengthscale)
    other = ExactGP(lengthscale_lower=0.05, hyper_points=100, seed=8)
    other.fit(x, u)
    assert not torch.equal(gp.lengthscale, other.lengthscale)
    # the posterior is the exact one on all 300 points with the subset's hyperparameters
    full = ExactGP(lengthscale_lower=0.05)
    full.fit(x, u)
    full._model.load_state_dict(gp._hyper)
    full._factorize()
    xs = torch.randn(40, 4, dtype=torch.float64)
    torch.testing.assert_close(gp.predict_mean(xs), full.predict_mean(xs), rtol=0, atol=1e-10)
    torch.testing.assert_close(gp.posterior(xs).variance, full.posterior(xs).variance, rtol=0, atol=1e-10)
    # with fewer points than hyper_points every point is used
    small = ExactGP(lengthscale_lower=0.05, hyper_points=100)
    small.fit(x[:60], u[:60])
    assert small.last_refit["hyper_points"] == 60


def test_hyper_points_survives_save_and_load(tmp_path):
    x, u = _data(200)
    gp = ExactGP(lengthscale_lower=0.05, hyper_points=80, mll="dense")
    gp.fit(x, u)
    loaded = ExactGP.load(gp.save(tmp_path / "gp.pt"))
    assert loaded.hyper_points == 80 and loaded.mll == "dense"
    xs = torch.randn(10, 4, dtype=torch.float64)
    torch.testing.assert_close(loaded.predict_mean(xs), gp.predict_mean(xs), rtol=0, atol=1e-12)


@pytest.mark.parametrize("kwargs,match", [
    ({"mll": "cg"}, "^ExactGP: mll must be one of"),
    ({"hyper_points": 1}, "^ExactGP: hyper_points must be None or an integer >= 2"),
    ({"hyper_points": 2.5}, "^ExactGP: hyper_points must be None or an integer >= 2"),
    ({"hyper_points": True}, "^ExactGP: hyper_points must be None or an integer >= 2"),
])
def test_bad_settings_are_refused(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        ExactGP(**kwargs)
