"""Tables over seeds of a study directory, with their statistics (RESULTS.md's "Current results").

    .venv/bin/python scripts/seed_table.py results/heldout
    .venv/bin/python scripts/seed_table.py results/heldout results/ablations30 --reference full --allow-mixed \\
        --alias recommended=fast --budget 30 --out results/ablations30/table.md

For every evaluation (and budget) the table has one row per scenario x approximator: the rate per
seed, mean +- sd [95 % t-interval over seeds], the worst seed, and a bootstrap interval over the
test set's starts.  Rates: ``success`` without a hand-over, ``reached`` (1e-3) with one.  With
``--reference`` every other row is compared with that scenario by Welch's t-test (difference,
degrees of freedom, p, Holm-adjusted p over the comparisons of one table, and the smallest
difference the seeds could have detected).  Cells whose runs were started from different source
commits (``run.json``'s ``provenance``) are refused unless ``--allow-mixed``; the commits are listed
under the tables.
"""

from __future__ import annotations

import argparse
import csv
import json
import re
import sys
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torchtraj.evaluation.layout import budget_dir_name  # noqa: E402
from torchtraj.study.stats import bootstrap_rate, holm, summarize, welch  # noqa: E402

CELL = re.compile(r"^(?P<scenario>.+)__(?P<approximator>.+)__seed(?P<seed>\d+)$")


def outcomes(folder: Path) -> tuple[list[str], np.ndarray, str]:
    """Start keys, 0/1 outcomes and the metric's name of one evaluation folder: ``reached`` (1e-3)
    when it flew the hand-over (its ``summary.json`` says so), else ``success``."""
    settings = json.loads((folder / "summary.json").read_text()).get("settings", {})
    metric = "reached" if settings.get("handover") else "success"
    with open(folder / "per_trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    values = np.array([1.0 if str(r[metric]).strip() in ("1", "True", "true") else 0.0 for r in rows])
    return [r["key"] for r in rows], values, metric


def run_budget(cell: Path) -> int | None:
    """The ``budget`` of the cell's fit (``run/config.yaml``), None when it is not recorded."""
    config = cell / "run" / "config.yaml"
    if not config.is_file():
        return None
    import yaml

    value = (yaml.safe_load(config.read_text()) or {}).get("budget")
    return value if isinstance(value, int) else None


def collect(study_dirs: list[Path], budget: int | None, aliases: dict[str, str] | None = None) -> dict:
    """``{evaluation: {(scenario, approximator): {seed: (keys, outcomes, metric)}}}``.

    With ``budget``, a learning-curve cell's ``<evaluation>/budget_<k>`` folder, or the evaluation
    itself of a cell whose run stopped at that budget (a study without budget folders); ``aliases``
    rename approximators (``recommended`` -> ``fast``: the same configuration under two names)."""
    table: dict = defaultdict(lambda: defaultdict(dict))
    for study in study_dirs:
        for cell in sorted(p for p in study.iterdir() if p.is_dir()):
            m = CELL.match(cell.name)
            if not m:
                continue
            approximator = (aliases or {}).get(m["approximator"], m["approximator"])
            for evaluation in sorted(p for p in cell.iterdir() if p.is_dir() and p.name != "run"):
                folder = evaluation if budget is None else evaluation / budget_dir_name(budget)
                if budget is not None and not folder.is_dir() and run_budget(cell) == budget:
                    folder = evaluation
                if not (folder / "per_trajectory.csv").exists() or not (folder / "summary.json").exists():
                    continue
                table[evaluation.name][(m["scenario"], approximator)][int(m["seed"])] = outcomes(folder)
    return table


def render(table: dict, evaluations: list[str] | None, reference: str | None, budget: int | None) -> str:
    lines = []
    for evaluation in evaluations or sorted(table):
        rows = table.get(evaluation)
        if not rows:
            continue
        metric = next(iter(next(iter(rows.values())).values()))[2]
        title = f"### {evaluation}" + (f" after {budget} trajectories" if budget else "")
        rule = ("reached 1e-3 with the LQR-PI hand-over" if metric == "reached"
                else "closest distance to the goal < 0.15 without leaving the state box")
        lines += [title, "", f"rate: `{metric}` per start ({rule})", "",
                  "| scenario x approximator | per seed (%) | mean +- sd [95 % t-interval, clipped to 0-100] | worst | "
                  "bootstrap over starts |", "|---|---|---|---|---|"]
        rates = {}
        for (scenario, approx), seeds in sorted(rows.items()):
            per_seed = {s: float(v[1].mean()) for s, v in sorted(seeds.items())}
            rates[(scenario, approx)] = list(per_seed.values())
            s = summarize(list(per_seed.values()))
            keys = [v[0] for v in seeds.values()]
            boot = ""
            if all(k == keys[0] for k in keys):
                lo, hi = bootstrap_rate(np.stack([v[1] for v in seeds.values()]))
                boot = f"[{100 * lo:.1f}, {100 * hi:.1f}]"
            seeds_txt = ", ".join(f"{100 * r:.1f}" for r in per_seed.values())
            lines.append(f"| {scenario} x {approx} | {seeds_txt} (seeds {', '.join(map(str, per_seed))}) | "
                         f"{s.fmt(bounds=(0.0, 1.0))} | {100 * s.min:.1f} | {boot} |")
        lines.append("")
        if reference:
            refs = [k for k in rates if k[0] == reference]
            comparisons = [(k, ref) for ref in refs for k in rates if k[1] == ref[1] and k != ref]
            tests = [(k, ref, welch(rates[k], rates[ref])) for k, ref in comparisons
                     if len(rates[k]) > 1 and len(rates[ref]) > 1]
            if tests:
                adjusted = holm([t.p for _, _, t in tests])
                lines += [f"against `{reference}` (Welch's t; Holm over the {len(tests)} comparisons of this table)",
                          "", "| row | difference (points) | t | df | p | Holm p | detectable (80 % power) |",
                          "|---|---|---|---|---|---|---|"]
                for (k, _, t), p_holm in zip(tests, adjusted):
                    lines.append(f"| {k[0]} x {k[1]} | {100 * t.difference:+.1f} | {t.t:.2f} | {t.df:.1f} | "
                                 f"{t.p:.3f} | {p_holm:.3f} | {100 * t.detectable:.1f} |")
                lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("studies", nargs="+", type=Path)
    parser.add_argument("--budget", type=int, default=None, help="a learning-curve study's budget folder")
    parser.add_argument("--evaluations", nargs="*", default=None)
    parser.add_argument("--reference", default=None, help="scenario every other row is compared with")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--alias", nargs="*", default=[], metavar="NAME=AS",
                        help="tabulate approximator NAME as AS (one configuration named differently in two studies)")
    parser.add_argument("--allow-mixed", action="store_true",
                        help="tabulate cells whose runs were started from different source commits")
    args = parser.parse_args()
    for study in args.studies:
        if not study.is_dir():
            parser.error(f"{study} does not exist or is not a directory")
    commits = run_commits(args.studies)
    if len(set(commits.values())) > 1 and not args.allow_mixed:
        listing = "; ".join(f"{c}: {n}" for c, n in sorted(Counter(commits.values()).items()))
        parser.error(f"the cells' runs come from {len(set(commits.values()))} source commits ({listing}); "
                     "rerun them at one commit or pass --allow-mixed (and say so beside the table)")
    bad = [a for a in args.alias if a.count("=") != 1 or not all(a.split("="))]
    if bad:
        parser.error(f"--alias takes NAME=AS, got {bad}")
    aliases = dict(a.split("=") for a in args.alias)
    text = render(collect(args.studies, args.budget, aliases), args.evaluations, args.reference, args.budget)
    counts = Counter(commits.values())
    text += (f"\n{len(commits)} cells; runs started at commit(s): "
             + ", ".join(f"{c} ({n})" for c, n in sorted(counts.items())) + "\n")
    if args.out:
        args.out.write_text(text + "\n")
    print(text)


def run_commits(study_dirs: list[Path]) -> dict[str, str]:
    """``{cell: commit}`` from each cell's ``run/run.json`` (``provenance.commit``; "unrecorded" before it)."""
    out = {}
    for study in study_dirs:
        for cell in study.iterdir():
            run_json = cell / "run" / "run.json"
            if CELL.match(cell.name) and run_json.exists():
                info = json.loads(run_json.read_text())
                out[f"{study.name}/{cell.name}"] = (info.get("provenance") or {}).get("commit") or "unrecorded"
    return out


if __name__ == "__main__":
    main()
