"""Closed-loop rollouts of the Manutec r3 under an exact-GP policy: batched torch vs a scipy loop.

    .venv/bin/python bench/simulate.py                 # 300 rollouts, scipy on all 300
    .venv/bin/python bench/simulate.py --n-scipy 30    # scipy on the first 30, time scaled to 300

The policy is a real ``approximators.ExactGP`` (RBF, 1500 training points, a few
L-BFGS iterations) fitted to a gravity-compensating PD law on states between
``x_0`` and the goal, so every call costs an exact-GP mean with 1500 points and the
rollouts move like a stabilising controller.  Starts: the paper's distance groups
(50 at each of 0.05 ... 0.3 from ``x_0``); horizon 3 x 0.5 s; ``rtol=1e-8, atol=1e-9``.

- torch: :func:`torchtraj.simulation.simulate`, one batch of 300, DOPRI5 with
  per-trajectory step sizes (and fixed-step RK4 at ``--rk4-step``);
- scipy: ``solve_ivp(RK45)`` one trajectory at a time, the same GP mean called on
  ``(1, 6)`` at every stage, CasADi dynamics, the same control clipping.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
from scipy.integrate import solve_ivp

# run as `python bench/simulate.py`: the project root must shadow bench/approximators.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from approximators import ExactGP  # noqa: E402
from torchtraj.simulation import LearnedPolicy, simulate  # noqa: E402
from torchtraj.systems import ManutecR3, ops  # noqa: E402
from torchtraj.systems.manutec_r3 import GEAR  # noqa: E402


def pd_law(system: ManutecR3, x: torch.Tensor, kp: float = 300.0, kd: float = 300.0) -> torch.Tensor:
    """Gravity compensation plus joint PD, in volts: the function the GP learns."""
    q, qd = x[:, :3], x[:, 3:]
    g = torch.stack(system.gravity_terms(list(q.unbind(-1)), ops.TORCH), -1)
    tau = g - kp * (q - torch.as_tensor(system.x_goal[:3]).to(x)) - kd * qd
    return tau / torch.tensor(GEAR).to(x)


def fit_gp(system: ManutecR3, n_train: int, seed: int) -> ExactGP:
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 1, (n_train, 1))
    x = (1 - s) * system.x0 + s * system.x_goal + rng.normal(0, 0.15, (n_train, 6)) * [1, 1, 1, 2, 2, 2]
    x = torch.tensor(x)
    u = system.control_box.clip(pd_law(system, x))
    gp = ExactGP(max_iter=5)
    gp.fit(x, u)
    return gp


def distance_group_starts(system: ManutecR3, n_per_group: int, seed: int) -> np.ndarray:
    """``6 n_per_group`` starts at 0.05, 0.1, ..., 0.3 from ``x_0``, random directions, inside the box."""
    rng = np.random.default_rng(seed)
    out = []
    for dist in np.repeat([0.05, 0.1, 0.15, 0.2, 0.25, 0.3], n_per_group):
        while True:
            d = rng.standard_normal(6)
            x = system.x0 + dist * d / np.linalg.norm(d)
            if system.state_box.contains(x):
                out.append(x)
                break
    return np.array(out)


def scipy_rollout(system, gp, x0, t_final, rtol, atol):
    f = system.casadi_dynamics()
    lo, hi = system.control_box.lower, system.control_box.upper

    def rhs(_t, x):
        u = gp.predict_mean(torch.from_numpy(x[None])).numpy()[0]
        return np.asarray(f(x, np.clip(u, lo, hi))).ravel()

    return solve_ivp(rhs, (0.0, t_final), x0, method="RK45", rtol=rtol, atol=atol)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--n", type=int, default=300, help="rollouts (multiple of 6)")
    parser.add_argument("--n-scipy", type=int, default=300, help="rollouts for the scipy loop")
    parser.add_argument("--n-train", type=int, default=1500)
    parser.add_argument("--horizon", type=float, default=1.5)
    parser.add_argument("--rk4-step", type=float, default=1e-2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--device", default="cpu")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    system = ManutecR3()
    t0 = time.perf_counter()
    gp = fit_gp(system, args.n_train, seed=0)
    print(f"ExactGP fit on {gp.n_train} points in {time.perf_counter() - t0:.1f} s; torch {torch.__version__}, "
          f"threads={torch.get_num_threads()}, device={args.device}")
    starts = distance_group_starts(system, args.n // 6, seed=1)
    x0 = torch.tensor(starts, device=args.device)
    if args.device != "cpu":
        gp.to(args.device)
    policy = LearnedPolicy(gp, system.control_box)
    rtol, atol = 1e-8, 1e-9
    simulate(system, policy, x0[:6], 0.05)  # warm-up

    def timed(**kw):
        if args.device != "cpu":
            torch.cuda.synchronize()
        t = time.perf_counter()
        res = simulate(system, policy, x0, args.horizon, **kw)
        if args.device != "cpu":
            torch.cuda.synchronize()
        return res, time.perf_counter() - t

    res, t_dp = timed(rtol=rtol, atol=atol)
    events = {e: res.event.count(e) for e in sorted(set(res.event))}
    print(f"torch dopri5: {len(starts)} rollouts in {t_dp:.2f} s ({t_dp / len(starts) * 1e3:.1f} ms/rollout); "
          f"{res.n_calls} batched calls, steps/rollout median {int(res.n_steps.median())} "
          f"max {int(res.n_steps.max())}; events {events}")
    res4, t_rk = timed(method="rk4", step_size=args.rk4_step)
    err = float((res4.x_final - res.x_final).abs().nan_to_num(0).max())
    print(f"torch rk4 h={args.rk4_step:g}: {t_rk:.2f} s ({t_rk / len(starts) * 1e3:.1f} ms/rollout); "
          f"{res4.n_calls} batched calls; max |x_final - dopri5| = {err:.1e}")

    n_sc = min(args.n_scipy, len(starts))
    gp_cpu = gp.to("cpu") if args.device != "cpu" else gp
    idx = np.linspace(0, len(starts) - 1, n_sc).astype(int)  # spread over all distance groups
    t = time.perf_counter()
    worst, nfev = 0.0, 0
    for i in idx:
        sol = scipy_rollout(system, gp_cpu, starts[i], float(res.event_time[i].cpu()), rtol, atol)
        nfev += sol.nfev
        worst = max(worst, float(np.abs(sol.y[:, -1] - res.x_final[i].cpu().numpy()).max()))
    t_sc = (time.perf_counter() - t) / n_sc * len(starts)
    note = "" if n_sc == len(starts) else f" (measured on {n_sc}, scaled to {len(starts)})"
    print(f"scipy RK45 loop: {t_sc:.1f} s for {len(starts)} rollouts{note}, {nfev / n_sc:.0f} fev/rollout; "
          f"max |x_final(scipy) - x_final(torch)| = {worst:.1e}")
    print(f"speed-up torch dopri5 vs scipy: {t_sc / t_dp:.1f}x; torch rk4 vs scipy: {t_sc / t_rk:.1f}x")


if __name__ == "__main__":
    main()
