"""The MPC ceiling on a subset of a stored test set (see torchtraj/evaluation/mpc.py).

    .venv/bin/python scripts/mpc_ceiling.py --testset data/cache/testsets/distance_groups \
        --per-group 5 --out results/ceiling

Writes ``<out>/mpc_per_start.csv`` (rewritten after every start, so an interrupted run keeps
what it computed and continues where it stopped) and ``<out>/mpc_summary.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from torchtraj.evaluation import load_testset
from torchtraj.evaluation.mpc import mpc_rollout
from torchtraj.io import atomic_write_text
from torchtraj.ocp import DirectCollocation
from torchtraj.systems import ManutecR3
from torchtraj.threads import pinned_threads


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--testset", default="data/cache/testsets/distance_groups")
    parser.add_argument("--per-group", type=int, default=5)
    parser.add_argument("--period", type=float, default=0.02)
    parser.add_argument("--horizon-factor", type=float, default=3.0)
    parser.add_argument("--intervals", type=int, default=50)
    parser.add_argument("--out", default="results/ceiling")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table_path = out / "mpc_per_start.csv"
    done = pd.read_csv(table_path) if table_path.is_file() else pd.DataFrame()
    rows = done.to_dict("records")
    seen = {r["key"] for r in rows}
    system = ManutecR3()
    problem = system.point_to_point()
    solver = DirectCollocation(system, problem, method="hermite_simpson", intervals=args.intervals,
                               ipopt_options={"tol": 1e-8, "max_iter": 1000})
    cases = load_testset(args.testset)
    chosen = []
    for group in dict.fromkeys(c.group for c in cases):
        chosen += [c for c in cases if c.group == group][: args.per_group]
    with pinned_threads(1):
        for i, case in enumerate(chosen):
            if case.key in seen:
                continue
            start = time.perf_counter()
            ref = case.trajectory
            r = mpc_rollout(system, problem, solver, ref.x[0], period=args.period,
                            horizon=args.horizon_factor * float(ref.final_time), warm_start=ref)
            rows.append({"key": case.key, "group": case.group, "distance": case.distance, "event": r.event,
                         "final_distance": r.final_distance, "end_time": r.end_time,
                         "end_time_ratio": r.end_time / float(ref.final_time), "success": r.success,
                         "reached": r.reached, "solves": r.solves, "failed_solves": r.failed_solves,
                         "wall_time": time.perf_counter() - start})
            atomic_write_text(table_path, pd.DataFrame(rows).to_csv(index=False))
            print(f"[{i + 1}/{len(chosen)}] {case.key} ({case.group}): {r.event}, d = {r.final_distance:.4f}, "
                  f"{r.solves} solves ({r.failed_solves} failed)", flush=True)
    table = pd.DataFrame(rows)
    summary = {"n": len(table), "successes": int(table["success"].sum()), "reached": int(table["reached"].sum()),
               "left_box": int((table["event"] == "left_box").sum()),
               "median_final_distance": float(np.median(table["final_distance"])),
               "median_end_time_ratio": float(np.median(table["end_time_ratio"])),
               "failed_solves": int(table["failed_solves"].sum()), "solves": int(table["solves"].sum()),
               "settings": vars(args)}
    atomic_write_text(out / "mpc_summary.json", json.dumps(summary, indent=1))
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
