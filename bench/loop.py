"""Wall time of a full learning run split by stage, and peak memory.

    .venv/bin/python bench/loop.py                                   # Manutec r3, GP, 30 trajectories
    .venv/bin/python bench/loop.py --config configs/manutec_r3.yaml   # any fit config
    .venv/bin/python bench/loop.py --from-run results/paper/full__gp__seed0/run   # split of a finished run
    .venv/bin/python bench/loop.py --refit-every 5                   # incremental GP updates (ExactGP only)

Stages come from the run's per-iteration log: solving (OCP solves, including warm-start
lookup and storing), fitting (filter + approximator refit), strategies (pools and the next
start, including their simulations) and bookkeeping (saving checkpoints and approximators).
"""

from __future__ import annotations

import argparse
import csv
import resource
import sys
import tempfile
import time
from pathlib import Path

# run as `python bench/loop.py`: the project root must shadow bench/approximators.py
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

STAGES = {"solving": "solve_time", "fitting": "fit_time", "strategies": "strategy_time",
          "bookkeeping": "bookkeeping_time"}


def stage_split(run_dir: Path) -> dict[str, float]:
    with open(run_dir / "log.csv") as fh:
        rows = list(csv.DictReader(fh))
    return {stage: sum(float(r.get(column) or 0.0) for r in rows) for stage, column in STAGES.items()} | {
        "iterations": len(rows), "successes": sum(int(r["success"]) for r in rows),
        "training points": int(rows[-1]["n_train"]) if rows else 0}


def report(split: dict, wall: float | None, peak_mb: float | None) -> None:
    total = sum(split[s] for s in STAGES)
    print(f"iterations {split['iterations']}, successful trajectories {split['successes']}, "
          f"final training points {split['training points']}")
    print(f"{'stage':<14}{'seconds':>10}{'share':>8}")
    for stage in STAGES:
        print(f"{stage:<14}{split[stage]:>10.1f}{split[stage] / total:>8.1%}")
    print(f"{'sum of stages':<14}{total:>10.1f}")
    if wall is not None:
        print(f"{'wall time':<14}{wall:>10.1f}   (includes start-up: imports, NLP build, logger)")
    if peak_mb is not None:
        print(f"peak resident memory {peak_mb:.0f} MiB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/manutec_r3_gp.yaml")
    parser.add_argument("--from-run", type=Path, default=None)
    parser.add_argument("--refit-every", type=int, default=None,
                        help="ExactGP: optimise hyperparameters every m-th fit, block-update the factor in between")
    parser.add_argument("--refit-nll-threshold", type=float, default=None,
                        help="ExactGP: also refit when the NLL per point degrades by this many nats")
    args = parser.parse_args()
    if args.from_run is not None:
        report(stage_split(args.from_run), None, None)
        return
    import torch

    from torchtraj.cli import TorchTrajCLI

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        start = time.perf_counter()
        extra = []
        if args.refit_every is not None:
            extra += ["--model.init_args.refit_every", str(args.refit_every)]
        if args.refit_nll_threshold is not None:
            extra += ["--model.init_args.refit_nll_threshold", str(args.refit_nll_threshold)]
        TorchTrajCLI(args=["fit", "--config", args.config, "--trainer.run_dir", str(run_dir),
                           "--trainer.progress", "false", "--trainer.logger", "none", *extra])
        wall = time.perf_counter() - start
        peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        report(stage_split(run_dir), wall, peak_mb)


if __name__ == "__main__":
    main()
