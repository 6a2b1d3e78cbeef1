"""The fast paths on another device: the exact GP (prediction, incremental update), the fused Manutec r3
dynamics and the batched simulator follow the inputs' device and agree with the CPU.

The checks run on CUDA where present (``gpu`` marker, skipped otherwise); the same checks also run
with the CPU as the "other" device so that the test code itself is exercised on every machine.
"""

from __future__ import annotations

import pytest
import torch

from approximators import ExactGP
from approximators.filters import KeepAll
from approximators.testing import smooth_function
from torchtraj.simulation import LearnedPolicy, simulate
from torchtraj.systems import ManutecR3


def _data(n: int, seed: int):
    gen = torch.Generator().manual_seed(seed)
    x = torch.rand(n, 6, generator=gen, dtype=torch.float64) * 2 - 1
    return x, smooth_function(x)


def _check_device_paths(device: str) -> None:
    device = torch.device(device)
    x, u = _data(120, 0)
    xq, _ = _data(40, 1)
    gp = ExactGP(max_iter=10, refit_every=3)
    gp.fit(x[:80], u[:80])
    ref_mean, ref_post = gp.predict_mean(xq), gp.posterior(xq)
    mean = gp.predict_mean(xq.to(device))  # moves the GP to the input's device
    assert mean.device.type == device.type and gp.device.type == device.type
    assert gp._cache["z"].device.type == device.type
    torch.testing.assert_close(mean.cpu(), ref_mean, rtol=1e-10, atol=1e-12)
    post = gp.posterior(xq.to(device))
    torch.testing.assert_close(post.variance.cpu(), ref_post.variance, rtol=1e-8, atol=1e-12)
    # an incremental update (kept hyperparameters, block-updated factor) on the device
    report = gp.add_data(x[80:].to(device), u[80:].to(device), KeepAll())
    assert report.fit.iterations == 0 and "block update" in report.fit.message
    cpu_gp = ExactGP.from_state_dict(gp.state_dict())  # fresh factorisation on the CPU
    torch.testing.assert_close(gp.predict_mean(xq.to(device)).cpu(), cpu_gp.predict_mean(xq), rtol=1e-9, atol=1e-11)

    robot = ManutecR3()
    xs, us = _data(50, 2)[0], torch.rand(50, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    xdot = robot.dynamics(xs.to(device), us.to(device))
    assert xdot.device.type == device.type
    torch.testing.assert_close(xdot.cpu(), robot.dynamics(xs, us), rtol=1e-12, atol=1e-12)

    policy = LearnedPolicy(cpu_gp, robot.control_box)
    gen = torch.Generator().manual_seed(4)
    x0 = torch.tensor(robot.x0) + 0.05 * torch.randn(6, 6, dtype=torch.float64, generator=gen)
    grid = torch.linspace(0, 0.2, 5, dtype=torch.float64)
    ref = simulate(robot, policy, x0, 0.2, grid)
    res = simulate(robot, policy, x0.to(device), 0.2, grid.to(device))
    assert res.x.device.type == device.type and res.event == ref.event
    torch.testing.assert_close(res.x_final.cpu(), ref.x_final, rtol=1e-7, atol=1e-9)
    torch.testing.assert_close(res.x.cpu(), ref.x, rtol=1e-7, atol=1e-9, equal_nan=True)


def test_device_paths_with_the_cpu_as_device():
    _check_device_paths("cpu")


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_device_paths_on_cuda():
    _check_device_paths("cuda")
