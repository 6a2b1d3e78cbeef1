"""Is a learned policy's closed loop stable at the goal?  One row per cell of a learning-curve study.

    python scripts/goal_stability.py                                   # results/curves, budget 30
    python scripts/goal_stability.py --study results/curves --budget 30 --out results/curves/goal_stability.csv

For the policy after ``budget`` trajectories (``load_policy(run, budget=...)``) it linearises the closed
loop ``xdot = f(x, clip(mean(x)))`` at ``x_goal`` by automatic differentiation and reports the largest
real part of the Jacobian's eigenvalues (negative: the closed loop contracts near the goal) and
``||xdot||`` at the goal (zero would make the goal an equilibrium), beside the cell's successes on the
distance-group evaluation and how many of its box exits came late (after 1.2 ``t_f,ref``: the
rollout had reached the goal region and drifted away).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def closed_loop_at(policy, x):
    """``xdot (n_x,)`` of the closed loop ``f(x, clip(mean(x)))`` at one state ``x (n_x,)``."""
    u = policy.problem.control_box.clip(policy.approximator.predict_mean(x[None], grad=True))
    return policy.system.dynamics(x[None], u)[0]


def main() -> None:
    import pandas as pd
    import torch

    from torchtraj.evaluation.layout import budget_dir_name
    from torchtraj.policy import load_policy
    from torchtraj.study.curves import scan_cells

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", type=Path, default=ROOT / "results" / "curves")
    parser.add_argument("--budget", type=int, default=30)
    parser.add_argument("--evaluation", default="distance_groups")
    parser.add_argument("--out", type=Path, default=None, help="also write the table as CSV")
    args = parser.parse_args()
    torch.set_num_threads(1)
    rows = []
    for cell in scan_cells(args.study):
        run = args.study / cell["name"] / "run"
        table = args.study / cell["name"] / args.evaluation / budget_dir_name(args.budget) / "per_trajectory.csv"
        if not table.is_file():
            continue
        policy = load_policy(run, budget=args.budget)
        goal = torch.as_tensor(policy.problem.x_goal, dtype=torch.float64)
        jacobian = torch.autograd.functional.jacobian(lambda x, p=policy: closed_loop_at(p, x), goal)
        evaluation = pd.read_csv(table)
        exits = evaluation[evaluation["event"] == "left_box"]
        rows.append({**{k: cell[k] for k in ("approximator", "scenario", "seed")},
                     "max_real_eigenvalue": float(torch.linalg.eigvals(jacobian).real.max()),
                     "xdot_norm_at_goal": float(closed_loop_at(policy, goal).norm()),
                     "successes": int(evaluation["success"].sum()), "n": len(evaluation),
                     "late_box_exits": int((exits["failure_time_fraction"] > 1.2).sum())})
    frame = pd.DataFrame(rows).sort_values(["approximator", "scenario", "seed"], ignore_index=True)
    print(frame.to_string(float_format=lambda v: f"{v:.2f}"))
    if args.out is not None:
        frame.to_csv(args.out, index=False, float_format="%.4g")


if __name__ == "__main__":
    main()
