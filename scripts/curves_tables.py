"""Markdown tables of a learning-curve study, per seed and over seeds (RESULTS.md's tables).

    python scripts/curves_tables.py                          # results/curves, printed
    python scripts/curves_tables.py --write RESULTS.md       # replaces the marked blocks in RESULTS.md

Two tables: every cell's counts per budget (successes on the distance-group set, reached 1e-3 with
the hand-over on the previous-work set), and per (approximator, scenario, budget) the mean, standard
deviation, min and max over seeds of the success percentage.  Only evaluations with a summary.json
(finished) count; a budget a cell has not reached shows as ``-``.  In RESULTS.md the blocks sit
between ``<!-- curves: seeds -->`` / ``<!-- /curves: seeds -->`` and ``<!-- curves: summary -->`` /
``<!-- /curves: summary -->``.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from torchtraj.errors import StoreError  # noqa: E402
from torchtraj.study.curves import curve_table, scan_cells  # noqa: E402

SUCCESS, REACHED = "distance_groups", "previous_work_lqr_joints"


def _counts(study: Path, evaluation: str, metric: str):
    try:
        table = curve_table(study, evaluation, scan_cells(study))
    except StoreError:  # no evaluation of this kind yet
        return None
    table["count"] = (table[metric] * table["n"] / 100).round()
    return table


def seeds_table(study: Path, success_evaluation: str = SUCCESS, reached_evaluation: str = REACHED) -> str:
    """Every cell's counts per budget: successes of ``success_evaluation``, reached of ``reached_evaluation``."""
    success = _counts(study, success_evaluation, "success")
    reached = _counts(study, reached_evaluation, "reached")
    budgets = sorted(set(success["budget"]) | (set(reached["budget"]) if reached is not None else set()))
    keys = sorted({tuple(r) for r in success[["approximator", "scenario", "seed"]].itertuples(index=False)})

    def row_of(table, key):
        if table is None:
            return ["-"] * len(budgets)
        sub = table[(table.approximator == key[0]) & (table.scenario == key[1]) & (table.seed == key[2])]
        got = dict(zip(sub["budget"], sub["count"]))
        return [str(int(got[b])) if b in got else "-" for b in budgets]

    head = " / ".join(str(b) for b in budgets)
    lines = [f"| approximator | scenario | seed | successes /300 at {head} | reached 1e-3 /200 at {head} |",
             "|---|---|---|---|---|"]
    for key in keys:
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | {' / '.join(row_of(success, key))} | "
                     f"{' / '.join(row_of(reached, key))} |")
    return "\n".join(lines)


def _spread(values) -> str:
    std = values.std(ddof=1) if len(values) > 1 else 0.0
    return f"{values.mean():.1f} +- {std:.1f}"


def summary_table(study: Path, success_evaluation: str = SUCCESS, reached_evaluation: str = REACHED) -> str:
    """Per (approximator, scenario, budget): mean, std, min and max over seeds, in percent."""
    lines = ["| approximator | scenario | trajectories | seeds | success % mean +- std | min - max "
             "| reached % mean +- std | min - max |", "|---|---|---|---|---|---|---|---|"]
    success = _counts(study, success_evaluation, "success")
    reached = _counts(study, reached_evaluation, "reached")
    for (approx, scenario, budget), sub in success.groupby(["approximator", "scenario", "budget"]):
        line = (f"| {approx} | {scenario} | {budget} | {len(sub)} | {_spread(sub.success)} | "
                f"{sub.success.min():.1f} - {sub.success.max():.1f} |")
        r = None if reached is None else reached[(reached.approximator == approx) & (reached.scenario == scenario)
                                                 & (reached.budget == budget)]
        if r is None or r.empty:
            line += " - | - |"
        else:
            line += f" {_spread(r.reached)} ({len(r)}) | {r.reached.min():.1f} - {r.reached.max():.1f} |"
        lines.append(line)
    return "\n".join(lines)


def replace_block(text: str, name: str, body: str) -> str:
    pattern = re.compile(rf"(<!-- curves: {name} -->\n)(?:.*?\n)?(<!-- /curves: {name} -->)", re.S)
    if not pattern.search(text):
        raise SystemExit(f"no <!-- curves: {name} --> block in the file")
    return pattern.sub(lambda m: m.group(1) + body + "\n" + m.group(2), text)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--study", type=Path, default=ROOT / "results" / "curves")
    parser.add_argument("--write", type=Path, default=None, help="replace the marked blocks of this file")
    args = parser.parse_args()
    seeds, summary = seeds_table(args.study), summary_table(args.study)
    if args.write is None:
        print(seeds, summary, sep="\n\n")
        return
    text = args.write.read_text()
    text = replace_block(replace_block(text, "seeds", seeds), "summary", summary)
    args.write.write_text(text)


if __name__ == "__main__":
    main()
