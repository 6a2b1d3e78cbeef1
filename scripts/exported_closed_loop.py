"""The exported law in the evaluation's closed loop against the library's, from every start of a test set.

    .venv/bin/python scripts/exported_closed_loop.py --policy RUN --testset data/cache/testsets/distance_groups
    .venv/bin/python scripts/exported_closed_loop.py --policy RUN --budget 30 --testset DIR --no-handover

Exports the run's policy (``--budget`` / ``--attempt``: an earlier approximator) to a temporary file,
flies both laws from the test set's starts (:func:`torchtraj.export_check.closed_loop_agreement`) and
prints how many starts end with the same event and the largest differences of the final states and
event times; exits 1 when an event differs or a difference exceeds ``--tol`` / ``--time-tol``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv: list[str] | None = None) -> int:
    import torch

    from torchtraj.evaluation.testset import load_testset
    from torchtraj.export_check import closed_loop_agreement
    from torchtraj.policy import load_policy

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--policy", type=Path, required=True, help="a run directory")
    parser.add_argument("--testset", type=Path, required=True, help="a stored test set (its starts are used)")
    parser.add_argument("--budget", type=int, default=None, help="the policy after this many trajectories")
    parser.add_argument("--attempt", type=int, default=None, help="the policy after this attempt")
    parser.add_argument("--no-handover", action="store_true", help="the learned law alone, no LQR-PI hand-over")
    parser.add_argument("--exit-distance", default="joints", choices=["state", "joints"],
                        help="the hand-over's exit measure (default joints, as the studies evaluate)")
    parser.add_argument("--horizon", type=float, default=10.0, help="seconds (the evaluation's default)")
    parser.add_argument("--tol", type=float, default=1e-8, help="largest allowed final-state difference")
    parser.add_argument("--time-tol", type=float, default=1e-3,
                        help="largest allowed event-time difference in seconds (a goal approached at 1e-4/s "
                             "turns a 1e-9 state difference into a 1e-5 s one)")
    args = parser.parse_args(argv)

    policy = load_policy(args.policy, budget=args.budget, attempt=args.attempt)
    x0 = torch.stack([torch.as_tensor(case.trajectory.x[0]) for case in load_testset(args.testset)])
    handover = not args.no_handover
    settings = {"exit_distance": args.exit_distance} if handover else {}
    with tempfile.TemporaryDirectory() as folder:
        report = closed_loop_agreement(policy, policy.export(Path(folder) / "policy.pt2"), x0, args.horizon,
                                       handover, **settings)
    same = sum(a == b for a, b in zip(report.library_events, report.exported_events))
    print(f"{args.policy} on {args.testset} ({len(x0)} starts, hand-over {handover}): same event from "
          f"{same} of {len(x0)}; max |x_final difference| {report.max_final_difference:.3g}, "
          f"max |event time difference| {report.max_time_difference:.3g}")
    ok = report.same_events and report.max_final_difference <= args.tol \
        and report.max_time_difference <= args.time_tol
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
