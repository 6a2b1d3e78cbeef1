"""The README's main job (placeholder until the learning loop lands): the Manutec r3 at its
goal, and a short open-loop simulation under the gravity-holding control."""

from __future__ import annotations

import numpy as np
import torch
from scipy.integrate import solve_ivp

from torchtraj.systems import ManutecR3


def main() -> None:
    robot = ManutecR3()
    print(f"{robot}: n_x={robot.n_x}, n_u={robot.n_u}")
    print("x_goal =", robot.x_goal, " u_goal =", np.round(robot.u_goal, 6))
    print("xdot(x_goal, u_goal) =", robot.dynamics(robot.x_goal, robot.u_goal).numpy())
    print("tip at x_goal [m] =", robot.end_effector(robot.x_goal).numpy())

    def rhs(_t, x):
        return robot.dynamics(torch.from_numpy(x), torch.from_numpy(robot.u_goal)).numpy()

    x_start = robot.x_goal + np.array([0.0, 0.02, -0.02, 0.0, 0.0, 0.0])
    sol = solve_ivp(rhs, (0.0, 0.3), x_start, t_eval=np.linspace(0, 0.3, 4), rtol=1e-8, atol=1e-9)
    for t, x in zip(sol.t, sol.y.T):
        print(f"t={t:.2f}s  x={np.round(x, 4)}")


if __name__ == "__main__":
    main()
