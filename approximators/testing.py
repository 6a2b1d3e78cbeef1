"""The contract every approximator backend must pass (pytest; import it only from tests).

Subclass :class:`ApproximatorContract` in a ``Test*`` class and supply
``make_approximator()``; pytest then runs the whole suite for that backend::

    class TestMyBackend(ApproximatorContract):
        def make_approximator(self):
            return MyBackend(seed=0)

The suite fits each backend once on a smooth 6-D -> 3-D function (cached per
class) and checks shapes, dtype/device, variance behaviour, accuracy,
gradients, determinism, (de)serialisation (also in a fresh process), the sampling
conventions (BoTorch's ``rsample(sample_shape)``, fresh draws, ``generator``), ``.to(device, dtype)``
and typed errors on bad input.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from approximators.base import Approximator
from approximators.filters import KeepAll
from approximators.posterior import SamplePosterior
from torchtraj.errors import DTypeError, NonFiniteError, NotFittedError, ShapeError, StoreError

N_X, N_U = 6, 3
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
_FITTED: dict[type, Approximator] = {}


def smooth_function(x: torch.Tensor) -> torch.Tensor:
    """A smooth map ``(n, 6) -> (n, 3)`` with interactions in every output."""
    return torch.stack(
        [
            torch.sin(1.5 * x[:, 0]) + 0.5 * x[:, 1] * x[:, 2],
            torch.cos(x[:, 3] + 0.5 * x[:, 0]) - 0.5 * x[:, 4] ** 2,
            torch.tanh(x[:, 5] + x[:, 1]) + 0.3 * x[:, 2],
        ],
        dim=1,
    )


def make_data(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``x (n, 6)`` uniform in ``[-1, 1]^6`` and ``u = smooth_function(x)``, float64."""
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, N_X, generator=gen, dtype=torch.float64) * 2 - 1
    return x, smooth_function(x)


def far_points(n: int, seed: int) -> torch.Tensor:
    """``(n, 6)`` points with every coordinate of magnitude in ``[2.5, 3.5]`` (far outside the data)."""
    gen = torch.Generator().manual_seed(seed)
    mag = 2.5 + torch.rand(n, N_X, generator=gen, dtype=torch.float64)
    sign = torch.randint(0, 2, (n, N_X), generator=gen).to(torch.float64) * 2 - 1
    return mag * sign


class ApproximatorContract:
    """Backend-independent tests; subclasses implement :meth:`make_approximator`."""

    #: training-set size of the shared fit
    n_train: int = 200
    #: held-out RMSE must be below this fraction of the constant (training-mean) predictor's RMSE
    max_rmse_ratio: float = 0.5

    def make_approximator(self) -> Approximator:
        raise NotImplementedError

    # ------------------------------------------------------------------ helpers
    def fitted(self) -> Approximator:
        """The backend fitted once on the shared data (cached per test class; do not mutate)."""
        key = type(self)
        if key not in _FITTED:
            approx = self.make_approximator()
            approx.fit(*make_data(self.n_train, seed=0))
            _FITTED[key] = approx
        return _FITTED[key]

    def copy_of_fitted(self) -> Approximator:
        return Approximator.from_state_dict(self.fitted().state_dict(), trusted_classes=[type(self.fitted())])

    # ------------------------------------------------------------------ construction and fit
    def test_unfitted_raises_not_fitted(self):
        approx = self.make_approximator()
        assert not approx.is_fitted and approx.n_inputs is None and approx.n_outputs is None
        with pytest.raises(NotFittedError):
            approx.posterior(torch.zeros(2, N_X, dtype=torch.float64))
        with pytest.raises(NotFittedError):
            approx.predict_mean(torch.zeros(2, N_X, dtype=torch.float64))

    def test_dimensions_inferred_on_fit(self):
        approx = self.fitted()
        assert approx.is_fitted
        assert (approx.n_inputs, approx.n_outputs, approx.n_train) == (N_X, N_U, self.n_train)
        assert isinstance(approx.needs_full_batch, bool)

    def test_fit_reduces_error(self):
        approx = self.fitted()
        x_train, u_train = make_data(self.n_train, seed=0)
        x_test, u_test = make_data(300, seed=1)
        rmse = (approx.predict_mean(x_test) - u_test).square().mean().sqrt()
        baseline = (u_train.mean(dim=0) - u_test).square().mean().sqrt()
        assert rmse < self.max_rmse_ratio * baseline, (float(rmse), float(baseline))

    # ------------------------------------------------------------------ shapes, dtype, device
    def test_shapes(self):
        approx = self.fitted()
        x, _ = make_data(7, seed=2)
        post = approx.posterior(x)
        assert post.mean.shape == (7, N_U) and post.variance.shape == (7, N_U)
        assert approx.predict_mean(x).shape == (7, N_U)
        assert post.supports_sampling
        samples = post.sample(4)
        assert samples.shape == (4, 7, N_U)
        assert torch.isfinite(samples).all()

    def test_predict_mean_matches_posterior_mean(self):
        approx = self.fitted()
        x, _ = make_data(50, seed=3)
        torch.testing.assert_close(approx.predict_mean(x), approx.posterior(x).mean, rtol=1e-8, atol=1e-9)

    def test_predictions_do_not_depend_on_the_batch(self):
        approx = self.fitted()
        x, _ = make_data(40, seed=4)
        full = approx.posterior(x)
        one = [approx.posterior(x[i : i + 1]) for i in (0, 17, 39)]
        # equal up to round-off of differently blocked BLAS calls (GP weights alpha are large)
        for i, post in zip((0, 17, 39), one):
            torch.testing.assert_close(post.mean[0], full.mean[i], rtol=1e-8, atol=1e-9)
            torch.testing.assert_close(post.variance[0], full.variance[i], rtol=1e-6, atol=1e-10)
        torch.testing.assert_close(approx.predict_mean(x[5:25]), full.mean[5:25], rtol=1e-8, atol=1e-9)

    @pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
    def test_dtype_follows_input(self, dtype):
        approx = self.fitted()
        x, _ = make_data(20, seed=5)
        ref = approx.posterior(x)
        post = approx.posterior(x.to(dtype))
        assert post.mean.dtype == dtype and post.variance.dtype == dtype
        assert approx.predict_mean(x.to(dtype)).dtype == dtype
        assert post.sample(2).dtype == dtype
        tol = 1e-4 if dtype == torch.float32 else 1e-12
        torch.testing.assert_close(post.mean.to(torch.float64), ref.mean, rtol=tol, atol=tol)

    def test_numpy_input_gives_float64(self):
        approx = self.fitted()
        x, _ = make_data(5, seed=6)
        out = approx.predict_mean(x.numpy())
        assert out.dtype == torch.float64
        torch.testing.assert_close(out, approx.predict_mean(x), rtol=0, atol=0)

    @pytest.mark.parametrize("device", DEVICES)
    def test_device_follows_input(self, device):
        approx = self.copy_of_fitted()
        x, _ = make_data(10, seed=7)
        post = approx.posterior(x.to(device))
        assert post.mean.device.type == device and post.variance.device.type == device
        assert approx.predict_mean(x.to(device)).device.type == device
        torch.testing.assert_close(post.mean.cpu(), self.fitted().posterior(x).mean, rtol=1e-9, atol=1e-9)

    def test_to_moves_dtype_like_a_module(self):
        approx = self.copy_of_fitted()
        x, _ = make_data(10, seed=17)
        ref = approx.predict_mean(x)
        assert approx.to(dtype=torch.float32) is approx and approx.dtype == "float32"
        assert approx.config()["dtype"] == "float32" and approx.n_train == self.n_train
        # single precision (a GP's Cholesky factor of a nearly noise-free kernel matrix above all)
        torch.testing.assert_close(approx.predict_mean(x), ref, rtol=0.0, atol=1e-2)
        approx.to("cpu", torch.float64)  # the float32 round trip rounded the stored data, as a module's
        assert approx.dtype == "float64" and approx.predict_mean(x).dtype == torch.float64
        torch.testing.assert_close(approx.predict_mean(x), ref, rtol=0.0, atol=1e-2)
        same = self.copy_of_fitted()
        assert torch.equal(same.to(torch.float64).predict_mean(x), ref)  # no-op: already float64

    # ------------------------------------------------------------------ sampling (BoTorch's conventions)
    def test_posterior_follows_botorch_conventions(self):
        approx = self.fitted()
        x, _ = make_data(5, seed=18)
        post = approx.posterior(x)
        assert post.device == x.device and post.dtype == x.dtype
        assert post._extended_shape(torch.Size([2, 3])) == torch.Size([2, 3, 5, N_U])
        assert post.rsample(torch.Size([2, 3])).shape == (2, 3, 5, N_U)
        assert post.rsample().shape == (1, 5, N_U)
        assert post.sample((4,)).shape == (4, 5, N_U) and not post.sample((4,)).requires_grad
        torch.testing.assert_close(post.stddev, post.variance.sqrt())
        if isinstance(post, SamplePosterior):  # mean and variance are those of its function draws
            torch.testing.assert_close(post.mean, post.values.mean(dim=0))
            torch.testing.assert_close(post.variance, post.values.var(dim=0, correction=1))

    def test_draws_are_fresh_on_every_call_and_reproducible_by_generator(self):
        approx = self.fitted()
        x, _ = make_data(5, seed=19)
        post = approx.posterior(x)
        first, second = post.sample((8,)), post.sample((8,))
        assert not torch.equal(first, second)
        assert not torch.equal(approx.posterior(x).sample((8,)), approx.posterior(x).sample((8,)))
        again = [approx.posterior(x).sample((8,), generator=torch.Generator().manual_seed(3)) for _ in range(2)]
        assert torch.equal(again[0], again[1])
        torch.manual_seed(11)
        a = post.sample((8,))
        torch.manual_seed(11)
        assert torch.equal(a, post.sample((8,)))

    # ------------------------------------------------------------------ uncertainty
    def test_variance_nonnegative_and_smaller_near_data(self):
        approx = self.fitted()
        x_train, _ = make_data(self.n_train, seed=0)
        near = approx.posterior(x_train[:100]).variance
        far = approx.posterior(far_points(100, seed=8)).variance
        assert (near >= 0).all() and (far >= 0).all()
        assert torch.isfinite(near).all() and torch.isfinite(far).all()
        assert near.sum(dim=1).mean() < 0.5 * far.sum(dim=1).mean(), (float(near.mean()), float(far.mean()))

    # ------------------------------------------------------------------ gradients
    def test_predict_mean_tracks_no_grad_unless_asked(self):
        approx = self.fitted()
        x, _ = make_data(3, seed=9)
        x = x.clone().requires_grad_(True)
        assert not approx.predict_mean(x).requires_grad
        assert not approx.posterior(x).mean.requires_grad
        out = approx.predict_mean(x, grad=True)
        (grad,) = torch.autograd.grad(out[:, 0].sum(), x)
        h = 1e-4
        x0 = x.detach()
        for j in range(N_X):
            e = torch.zeros_like(x0)
            e[:, j] = h
            fd = (approx.predict_mean(x0 + e)[:, 0] - approx.predict_mean(x0 - e)[:, 0]) / (2 * h)
            torch.testing.assert_close(grad[:, j], fd, rtol=1e-4, atol=1e-5)

    # ------------------------------------------------------------------ determinism and refits
    def test_fit_is_deterministic(self):
        other = self.make_approximator()
        other.fit(*make_data(self.n_train, seed=0))
        x, _ = make_data(30, seed=10)
        assert torch.equal(other.predict_mean(x), self.fitted().predict_mean(x))
        assert torch.equal(other.posterior(x).variance, self.fitted().posterior(x).variance)

    def test_add_data_grows_training_set_and_refits(self):
        approx = self.copy_of_fitted()
        x_new, u_new = make_data(20, seed=11)
        report = approx.add_data(x_new, u_new, data_filter=KeepAll())
        assert report.filter.n_offered == 20 and report.filter.n_kept == 20
        assert approx.n_train == self.n_train + 20
        assert report.fit.n_points == self.n_train + 20
        assert "20 points offered, 20 kept" in report.summary()
        x_all, _ = approx.training_data
        torch.testing.assert_close(x_all[-20:], x_new)

    def test_failed_fit_leaves_model_intact(self):
        approx = self.copy_of_fitted()
        x, u = make_data(10, seed=12)
        before = approx.predict_mean(x)
        bad = u.clone()
        bad[3, 1] = float("nan")
        with pytest.raises(NonFiniteError):
            approx.fit(x, bad)
        assert approx.is_fitted and approx.n_train == self.n_train
        assert torch.equal(approx.predict_mean(x), before)

    # ------------------------------------------------------------------ serialisation
    def test_state_dict_round_trip(self):
        approx = self.fitted()
        fresh = self.make_approximator()
        fresh.load_state_dict(approx.state_dict())
        x, _ = make_data(25, seed=13)
        assert fresh.config() == approx.config()
        assert torch.equal(fresh.predict_mean(x), approx.predict_mean(x))
        assert torch.equal(fresh.posterior(x).variance, approx.posterior(x).variance)
        x_a, u_a = approx.training_data
        x_b, u_b = fresh.training_data
        assert torch.equal(x_a, x_b) and torch.equal(u_a, u_b)

    def test_save_load_identical(self, tmp_path: Path):
        approx = self.fitted()
        path = approx.save(tmp_path / "policy.pt")
        loaded = Approximator.load(path, trusted_classes=[type(approx)])  # a backend of your own must be trusted
        assert type(loaded) is type(approx) and loaded.is_fitted
        x, _ = make_data(25, seed=14)
        assert torch.equal(loaded.predict_mean(x), approx.predict_mean(x))
        post_a, post_b = approx.posterior(x), loaded.posterior(x)
        assert torch.equal(post_a.mean, post_b.mean) and torch.equal(post_a.variance, post_b.variance)
        assert type(approx).load(path).n_train == self.n_train

    def test_reload_in_new_process(self, tmp_path: Path):
        approx = self.fitted()
        path = approx.save(tmp_path / "policy.pt")
        x, _ = make_data(25, seed=15)
        torch.save(x, tmp_path / "x.pt")
        script = textwrap.dedent(
            f"""
            import torch
            torch.set_num_threads({torch.get_num_threads()})
            from approximators import Approximator
            a = Approximator.load({str(path)!r})
            x = torch.load({str(tmp_path / "x.pt")!r})
            p = a.posterior(x)
            torch.save({{"mean": p.mean, "var": p.variance, "pm": a.predict_mean(x)}}, {str(tmp_path / "out.pt")!r})
            """
        )
        root = Path(__file__).resolve().parents[1]
        cls = type(approx)
        env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(root), os.environ.get("PYTHONPATH", "")]),
                   TORCHTRAJ_TRUSTED_CLASSES=f"{cls.__module__}.{cls.__qualname__}")
        proc = subprocess.run([sys.executable, "-c", script], cwd=root, env=env, capture_output=True, text=True,
                              timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        out = torch.load(tmp_path / "out.pt")
        post = approx.posterior(x)
        torch.testing.assert_close(out["mean"], post.mean, rtol=1e-13, atol=1e-13)
        torch.testing.assert_close(out["var"], post.variance, rtol=1e-10, atol=1e-15)
        torch.testing.assert_close(out["pm"], approx.predict_mean(x), rtol=1e-13, atol=1e-13)

    def test_load_rejects_bad_files(self, tmp_path: Path):
        with pytest.raises(StoreError):
            Approximator.load(tmp_path / "missing.pt")
        junk = tmp_path / "junk.pt"
        junk.write_bytes(b"not a torch file")
        with pytest.raises(StoreError):
            Approximator.load(junk)
        torch.save({"format": "something else"}, tmp_path / "other.pt")
        with pytest.raises(StoreError):
            Approximator.load(tmp_path / "other.pt")

    # ------------------------------------------------------------------ bad input
    def test_bad_input_raises_typed_errors(self):
        approx = self.fitted()
        x, u = make_data(10, seed=16)
        with pytest.raises(ShapeError):
            approx.posterior(x[:, :5])
        with pytest.raises(ShapeError):
            approx.predict_mean(x[0])
        nan_x = x.clone()
        nan_x[2, 3] = float("inf")
        with pytest.raises(NonFiniteError):
            approx.predict_mean(nan_x)
        with pytest.raises(DTypeError):
            approx.posterior([["a"] * N_X])
        fresh = self.make_approximator()
        with pytest.raises(ShapeError):
            fresh.fit(x, u[:9])
        with pytest.raises(ShapeError):
            fresh.fit(x[:0], u[:0])
        with pytest.raises(ShapeError):
            fresh.fit(x[:, 0], u)
        with pytest.raises(ShapeError):
            self.copy_of_fitted().fit(np.zeros((10, 4)), u)
