"""MC-dropout and ensemble specifics, the Lightning data module, and YAML (class_path) selection of backends."""

import jsonargparse
import pytest
import torch

from approximators import (
    Approximator,
    DeepEnsemble,
    ExactGP,
    MCDropoutMLP,
    QRFilter,
    TrainingDataModule,
)
from approximators.lightning_module import MLPRegression
from approximators.network import MLPNetwork
from approximators.testing import make_data
from torchtraj.errors import ConfigError, NotFittedError, ShapeError

SMALL = dict(width=16, depth=2, batch_size=64, max_epochs=40, patience=10, lr=3e-3)


# ---------------------------------------------------------------------------- data module
def test_data_module_grows_and_splits_deterministically():
    dm = TrainingDataModule(batch_size=16, val_fraction=0.25, seed=3)
    x, u = make_data(40, seed=0)
    dm.append(x[:30], u[:30])
    dm.append(x[30:], u[30:])
    assert len(dm) == 40 and torch.equal(dm.x, x)
    dm.setup("fit")
    train = torch.cat([b[0] for b in dm.train_dataloader()])
    val = torch.cat([b[0] for b in dm.val_dataloader()])
    assert train.shape == (30, 6) and val.shape == (10, 6)
    rows = {tuple(r.tolist()) for r in torch.cat([train, val])}
    assert len(rows) == 40  # disjoint and covering
    assert [b[0].shape[0] for b in dm.train_dataloader()] == [16, 14]
    again = TrainingDataModule(batch_size=16, val_fraction=0.25, seed=3)
    again.set_data(x, u)
    assert torch.equal(torch.cat([b[0] for b in again.val_dataloader()]), val)


def test_data_module_full_batch_and_no_validation():
    x, u = make_data(12, seed=1)
    dm = TrainingDataModule(batch_size=None, val_fraction=0.1)
    dm.set_data(x, u)
    batches = list(dm.train_dataloader())
    assert len(batches) == 1 and torch.equal(batches[0][0], x)  # 10 % of 12 < min_val: no split
    assert not dm.has_validation and dm.val_dataloader() == []


def test_data_module_bad_input():
    dm = TrainingDataModule()
    with pytest.raises(NotFittedError):
        _ = dm.x
    x, u = make_data(5, seed=2)
    dm.append(x, u)
    with pytest.raises(ShapeError):
        dm.append(x[:, :3], u)
    with pytest.raises(ShapeError):
        dm.append(x, u[:4])
    with pytest.raises(ConfigError):
        TrainingDataModule(batch_size=0)
    with pytest.raises(ConfigError):
        TrainingDataModule(val_fraction=1.0)


# ---------------------------------------------------------------------------- MC dropout
def test_dropout_passes_are_unbiased_for_a_linear_read_out():
    """With one hidden layer the output is linear in the masked activations, so the mean over masks equals
    the no-dropout network exactly in expectation: checks the masks' Bernoulli(1-p)/(1-p) scaling."""
    torch.manual_seed(0)
    net = MLPNetwork(6, 3, width=32, depth=1, dropout=0.3).to(torch.float64).eval()
    x, _ = make_data(5, seed=3)
    gen = torch.Generator().manual_seed(0)
    passes = net(x, masks=net.sample_masks(20000, gen))
    plain = net(x)[0]
    se = passes.std(0) / 20000**0.5
    assert ((passes.mean(0) - plain).abs() < 5 * se).all()
    keep = torch.cat([m.flatten() for m in net.sample_masks(5000, gen)]).mean()
    assert abs(float(keep) - 0.7) < 0.01


def test_mc_dropout_posterior_is_mean_and_variance_of_fixed_passes():
    x, u = make_data(100, seed=4)
    mlp = MCDropoutMLP(dropout=0.2, num_samples=25, **SMALL)
    mlp.fit(x, u)
    xt, _ = make_data(8, seed=5)
    z = mlp.input_standardizer.transform(xt)
    passes = mlp._net(z, masks=mlp._masks)
    assert passes.shape == (25, 8, 3)
    std = mlp.output_standardizer.std
    post = mlp.posterior(xt)
    torch.testing.assert_close(post.variance, passes.var(0) * std**2)
    torch.testing.assert_close(post.mean, mlp.output_standardizer.inverse(passes.mean(0)))
    assert not torch.equal(post.sample(2)[0], post.sample(2)[0])  # fresh masks on every draw


def test_fit_leaves_global_state_alone():
    x, u = make_data(60, seed=6)
    rng = torch.random.get_rng_state()
    dtype, det = torch.get_default_dtype(), torch.are_deterministic_algorithms_enabled()
    threads = torch.get_num_threads()
    MCDropoutMLP(**SMALL).fit(x, u)
    assert torch.equal(torch.random.get_rng_state(), rng)
    assert torch.get_default_dtype() == dtype and torch.are_deterministic_algorithms_enabled() == det
    assert torch.get_num_threads() == threads


def test_early_stopping_stops_before_max_epochs():
    x, u = make_data(200, seed=7)
    mlp = MCDropoutMLP(width=16, depth=2, batch_size=200, max_epochs=400, patience=3, lr=3e-2)
    report = mlp.fit(x, u)
    assert report.iterations < 400 and report.val_loss is not None


def test_warm_start_continues_from_previous_weights():
    x, u = make_data(150, seed=8)
    warm = MCDropoutMLP(warm_start=True, **{**SMALL, "max_epochs": 80})
    warm.fit(x, u)
    cold = MCDropoutMLP(**{**SMALL, "max_epochs": 1})
    cold.fit(x, u)
    warm.max_epochs = 1
    report = warm.fit(x, u)
    xt, ut = make_data(200, seed=9)
    err_warm = (warm.predict_mean(xt) - ut).square().mean()
    err_cold = (cold.predict_mean(xt) - ut).square().mean()
    assert report.warm_start and err_warm < 0.5 * err_cold


# ---------------------------------------------------------------------------- ensemble
def test_ensemble_variance_is_spread_of_members():
    x, u = make_data(100, seed=10)
    ens = DeepEnsemble(n_members=3, **SMALL)
    ens.fit(x, u)
    xt, _ = make_data(6, seed=11)
    members = ens.output_standardizer.inverse(ens._net(ens.input_standardizer.transform(xt)))
    assert members.shape == (3, 6, 3)
    assert (members[0] - members[1]).abs().max() > 1e-4  # members differ (own initialisations)
    post = ens.posterior(xt)
    torch.testing.assert_close(post.mean, members.mean(0))
    torch.testing.assert_close(post.variance, members.var(0))
    draws = post.sample(10)
    assert all(any(torch.equal(d, m) for m in members) for d in draws)


def test_bad_neural_configuration():
    with pytest.raises(ConfigError):
        MCDropoutMLP(dropout=0.0)
    with pytest.raises(ConfigError):
        MCDropoutMLP(num_samples=1)
    with pytest.raises(ConfigError):
        MCDropoutMLP(activation="swish2")
    with pytest.raises(ConfigError):
        DeepEnsemble(n_members=1)
    with pytest.raises(ConfigError):
        DeepEnsemble(width=0)


def test_training_module_is_a_lightning_module():
    import lightning as L

    module = MLPRegression(MLPNetwork(6, 3, width=8, depth=1, dropout=0.1))
    assert isinstance(module, L.LightningModule)
    assert isinstance(module.configure_optimizers(), torch.optim.Adam)


# ---------------------------------------------------------------------------- YAML selection
@pytest.mark.parametrize(
    "yaml_text, cls",
    [
        ("model:\n  class_path: approximators.ExactGP\n  init_args:\n    kernel: matern52\n"
         "    data_filter:\n      class_path: approximators.QRFilter\n      init_args: {tol: 1.0e-8}\n", ExactGP),
        ("model:\n  class_path: approximators.MCDropoutMLP\n  init_args: {width: 32, dropout: 0.2}\n", MCDropoutMLP),
        ("model:\n  class_path: approximators.DeepEnsemble\n  init_args: {n_members: 3}\n", DeepEnsemble),
    ],
)
def test_backend_selected_by_class_path(tmp_path, yaml_text, cls):
    path = tmp_path / "model.yaml"
    path.write_text(yaml_text)
    parser = jsonargparse.ArgumentParser()
    parser.add_subclass_arguments(Approximator, "model")
    cfg = parser.parse_path(str(path))
    model = parser.instantiate(cfg).model
    assert type(model) is cls
    if cls is ExactGP:
        assert model.kernel == "matern52" and isinstance(model.data_filter, QRFilter)
        assert model.data_filter.tol == 1e-8
        assert model.config()["data_filter"]["init_args"]["tol"] == 1e-8


def test_fast_mean_uses_the_dropout_free_network():
    x, u = make_data(100, seed=12)
    mlp = MCDropoutMLP(dropout=0.1, fast_mean=True, **SMALL)
    mlp.fit(x, u)
    xt, _ = make_data(2000, seed=13)  # more than one chunk of MC passes
    plain = mlp.output_standardizer.inverse(mlp._net(mlp.input_standardizer.transform(xt))[0])
    torch.testing.assert_close(mlp.predict_mean(xt), plain)
    post = mlp.posterior(xt)
    assert post.mean.shape == (2000, 3)
    # they differ by about the Monte Carlo error of 50 passes, stddev / sqrt(50)
    assert (mlp.predict_mean(xt) - post.mean).abs().mean() < 0.3 * post.stddev.mean()
