"""Where a learning run's time goes: per stage, per attempt, and inside the exact GP's fits.

    .venv/bin/python bench/fit_profile.py                                     # configs/manutec_r3.yaml
    .venv/bin/python bench/fit_profile.py --config configs/manutec_r3_fast.yaml
    .venv/bin/python bench/fit_profile.py --set model.init_args.hyper_points=null --set model.init_args.mll=gpytorch
    .venv/bin/python bench/fit_profile.py --from-run runs/manutec_r3          # a finished run's log.csv only

Stages come from the run's ``log.csv`` (solving, fitting = data filter + approximator fit,
strategies, bookkeeping).  Inside the fitting stage the script times, per attempt, the data
filter, the hyperparameter optimisation (how many marginal-likelihood evaluations it made, on how
many points), the kept-hyperparameter update (block update or full refactorisation) and the
factorisation after a refit.  The last line is issue 25's ratio: (fitting + strategies +
bookkeeping) / solving, which the recommended run should bring to at most 1.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # bench/approximators.py shadows the package

from loop import STAGES, stage_split  # noqa: E402  (bench/loop.py: the stage split of a run's log.csv)


def stage_table(run_dir: Path) -> dict[str, float]:
    """Print and return the stage totals of a run's ``log.csv``."""
    split = stage_split(run_dir)
    totals = {stage: split[stage] for stage in STAGES}
    total = sum(totals.values())
    print(f"{split['iterations']} attempts, {split['successes']} successful, "
          f"{split['training points']} training points at the end")
    print(f"{'stage':<14}{'seconds':>10}{'share':>8}")
    for stage, seconds in totals.items():
        print(f"{stage:<14}{seconds:>10.2f}{seconds / max(total, 1e-12):>8.1%}")
    print(f"{'sum':<14}{total:>10.2f}")
    return totals


class GPProbe:
    """Times the exact GP's pieces by wrapping its methods (the library is not changed)."""

    def __init__(self) -> None:
        from approximators import filters, gp

        self.events: list[dict] = []
        self.current: dict = {}
        probe = self

        def wrap(owner, name, kind):
            original = getattr(owner, name)

            def timed(*args, **kwargs):
                t0 = time.perf_counter()
                out = original(*args, **kwargs)
                probe.current[kind] = probe.current.get(kind, 0.0) + time.perf_counter() - t0
                return out

            setattr(owner, name, timed)

        wrap(filters._KernelFilter, "select", "filter")
        wrap(gp.ExactGP, "_optimise_dense", "optimise")
        wrap(gp.ExactGP, "_optimise_gpytorch", "optimise")
        wrap(gp.ExactGP, "_fit_keeping_hyperparameters", "update")
        wrap(gp.ExactGP, "_factorize", "factorise")
        original_fit = gp.ExactGP.fit

        def fit(gp_self, x, u, *args, **kwargs):
            probe.current.setdefault("n_points", int(x.shape[0]))
            gp_self.last_refit = None
            report = original_fit(gp_self, x, u, *args, **kwargs)
            if gp_self.last_refit is not None:
                probe.current.update(evaluations=gp_self.last_refit["evaluations"],
                                     hyper_points=gp_self.last_refit["hyper_points"])
            probe.current["kind"] = "refit" if gp_self.last_refit is not None else "update"
            probe.events.append(probe.current)
            probe.current = {}
            return report

        gp.ExactGP.fit = fit

    def report(self) -> None:
        if not self.events:
            print("(no exact-GP fits)")
            return
        print(f"\n{'fit':>4} {'kind':<7}{'points':>7}{'hyper on':>9}{'evals':>6}{'filter s':>10}"
              f"{'optimise s':>11}{'update s':>10}{'factor s':>10}")
        for i, e in enumerate(self.events):
            if e["kind"] == "refit" or i % 10 == 0 or i == len(self.events) - 1:
                print(f"{i + 1:>4} {e['kind']:<7}{e['n_points']:>7}{e.get('hyper_points', ''):>9}"
                      f"{e.get('evaluations', ''):>6}{e.get('filter', 0.0):>10.3f}{e.get('optimise', 0.0):>11.3f}"
                      f"{e.get('update', 0.0):>10.3f}{e.get('factorise', 0.0):>10.3f}")
        refits = [e for e in self.events if e["kind"] == "refit"]
        updates = [e for e in self.events if e["kind"] == "update"]
        evals = sum(e.get("evaluations", 0) for e in refits)
        print(f"\nfilter: {sum(e.get('filter', 0.0) for e in self.events):.2f} s over {len(self.events)} fits")
        print(f"hyperparameter refits: {len(refits)}, {evals} likelihood evaluations "
              f"({evals / max(len(refits), 1):.0f} per refit), "
              f"{sum(e.get('optimise', 0.0) for e in refits):.2f} s optimising, "
              f"{sum(e.get('factorise', 0.0) for e in refits):.2f} s factorising")
        print(f"kept-hyperparameter updates: {len(updates)}, {sum(e.get('update', 0.0) for e in updates):.2f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default="configs/manutec_r3.yaml")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="a dotted config override, e.g. budget=30 (repeatable)")
    parser.add_argument("--from-run", type=Path, default=None)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.from_run is not None:
        totals = stage_table(args.from_run)
    else:
        from torchtraj.cli import TorchTrajCLI

        probe = GPProbe()
        overrides = []
        for item in args.set:
            key, _, value = item.partition("=")
            overrides += [f"--{key}", value]
        with tempfile.TemporaryDirectory() as tmp:
            run_dir = Path(tmp) / "run"
            start = time.perf_counter()
            TorchTrajCLI(args=["fit", "--config", args.config, "--run.run_dir", str(run_dir),
                               "--run.progress", "false", "--run.logger", "none",
                               "--seed_everything", str(args.seed), *overrides])
            wall = time.perf_counter() - start
            print(f"config {args.config} {' '.join(args.set)}, seed {args.seed}; load before: "
                  f"{os.getloadavg()[0]:.1f}")
            totals = stage_table(run_dir)
        print(f"wall time {wall:.1f} s (start-up, NLP build and the final save included)")
        probe.report()
    other = totals["fitting"] + totals["strategies"] + totals["bookkeeping"]
    print(f"\n(fitting + strategies + bookkeeping) / solving = {other / max(totals['solving'], 1e-12):.2f}")


if __name__ == "__main__":
    main()
