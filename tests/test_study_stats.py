"""Seed statistics against closed forms and scipy's own definitions, and the seed table on a tiny study."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import stats as sps

from torchtraj.errors import ConfigError
from torchtraj.study.stats import bootstrap_rate, holm, summarize, welch

ROOT = Path(__file__).resolve().parents[1]


def test_summary_is_the_mean_sample_sd_and_t_interval():
    s = summarize([0.9, 0.95, 1.0, 0.85, 0.8])
    assert s.mean == pytest.approx(0.9) and s.sd == pytest.approx(math.sqrt(0.00625))
    half = sps.t.ppf(0.975, 4) * math.sqrt(0.00625) / math.sqrt(5)
    assert (s.lo, s.hi) == pytest.approx((0.9 - half, 0.9 + half))
    assert (s.min, s.max) == (0.8, 1.0)
    assert s.fmt().startswith("90.0 +- 7.9 [")
    assert summarize([0.9, 1.0, 0.6]).fmt(bounds=(0.0, 1.0)).endswith(", 100.0]")  # a rate's interval clipped
    one = summarize([0.5])
    assert math.isnan(one.sd) and math.isnan(one.lo) and one.fmt() == "50.0 +- n/a"


def test_welch_matches_the_formula_and_the_detectable_difference_grows_with_the_spread():
    a, b = [0.9, 0.92, 0.95, 0.91, 0.93], [0.8, 0.85, 0.9, 0.7, 0.75]
    w = welch(a, b)
    va, vb = np.var(a, ddof=1) / 5, np.var(b, ddof=1) / 5
    df = (va + vb) ** 2 / (va**2 / 4 + vb**2 / 4)  # Welch-Satterthwaite
    assert w.df == pytest.approx(df) and w.t == pytest.approx((np.mean(a) - np.mean(b)) / math.sqrt(va + vb))
    assert w.p == pytest.approx(2 * sps.t.sf(abs(w.t), df))
    assert w.detectable == pytest.approx((sps.t.ppf(0.975, df) + sps.t.ppf(0.8, df)) * math.sqrt(va + vb))
    wider = welch(a, [0.8, 0.95, 0.9, 0.6, 0.85])
    assert wider.detectable > w.detectable
    same = welch([0.5, 0.5], [0.5, 0.5])
    assert same.p == 1.0 and same.difference == 0.0
    with pytest.raises(ConfigError, match="^welch: need at least 2 values"):
        welch([0.5], [0.4, 0.6])


def test_holm_by_hand():
    # sorted p: 0.01 (x3 -> 0.03), 0.02 (x2 -> 0.04), 0.04 (x1 -> 0.04, monotone)
    assert holm([0.04, 0.01, 0.02]) == pytest.approx([0.04, 0.03, 0.04])
    assert holm([0.5, 0.6]) == pytest.approx([1.0, 1.0])
    with pytest.raises(ConfigError, match="^pvalues must lie in"):
        holm([1.5])


def test_bootstrap_over_starts_covers_the_rate_and_shrinks_with_more_starts():
    rng = np.random.default_rng(0)
    small = (rng.random((5, 50)) < 0.9).astype(float)
    large = (rng.random((5, 2000)) < 0.9).astype(float)
    lo_s, hi_s = bootstrap_rate(small)
    lo_l, hi_l = bootstrap_rate(large)
    assert lo_s <= small.mean() <= hi_s and lo_l <= large.mean() <= hi_l
    assert hi_l - lo_l < hi_s - lo_s
    with pytest.raises(ConfigError, match="^outcomes: expected"):
        bootstrap_rate(np.ones(5))


def _evaluation(folder: Path, outcomes: list[int], handover: bool) -> None:
    folder.mkdir(parents=True)
    column = "reached" if handover else "success"
    with open(folder / "per_trajectory.csv", "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["key", "success", "reached"])
        for i, v in enumerate(outcomes):
            w.writerow([f"s-{i}", bool(v) if column == "success" else True, bool(v) if column == "reached" else False])
    (folder / "summary.json").write_text(json.dumps({"overall": {}, "settings": {"handover": handover}}))


def test_seed_table_reads_a_study_and_compares_with_the_reference(tmp_path):
    rates = {"full": [[1, 1, 1, 0], [1, 1, 1, 1], [1, 1, 0, 1]], "noAdj": [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]}
    for scenario, seeds in rates.items():
        for seed, outcomes in enumerate(seeds):
            cell = tmp_path / f"{scenario}__gp__seed{seed}"
            _evaluation(cell / "dg" / "budget_030", outcomes, handover=False)
            _evaluation(cell / "pw" / "budget_030", [1 - v for v in outcomes], handover=True)
    out = subprocess.run([sys.executable, str(ROOT / "scripts" / "seed_table.py"), str(tmp_path), "--budget", "30",
                          "--reference", "full"], capture_output=True, text=True, check=True).stdout
    assert "| full x gp | 75.0, 100.0, 75.0 (seeds 0, 1, 2) | 83.3 +- 14.4 [" in out
    assert "| noAdj x gp | 25.0, 25.0, 25.0 (seeds 0, 1, 2) | 25.0 +- 0.0 [25.0, 25.0] | 25.0 |" in out
    assert "rate: `reached` per start (reached 1e-3 with the LQR-PI hand-over)" in out
    assert "| noAdj x gp | -58.3 |" in out  # the difference in the distance-group table
    assert "0 cells; runs started at commit(s): " in out  # no run.json here
    # runs started from different commits are refused unless allowed
    for seed, commit in ((0, "aaa"), (1, "bbb")):
        run = tmp_path / f"full__gp__seed{seed}" / "run"
        run.mkdir()
        (run / "run.json").write_text(json.dumps({"provenance": {"commit": commit}}))
    cmd = [sys.executable, str(ROOT / "scripts" / "seed_table.py"), str(tmp_path), "--budget", "30"]
    refused = subprocess.run(cmd, capture_output=True, text=True)
    assert refused.returncode == 2 and "come from 2 source commits" in refused.stderr
    allowed = subprocess.run([*cmd, "--allow-mixed"], capture_output=True, text=True, check=True).stdout
    assert "2 cells; runs started at commit(s): aaa (1), bbb (1)" in allowed


def test_seed_table_joins_a_study_without_budget_folders_under_an_alias(tmp_path):
    # a learning-curve study's budget_030 and a budget-30 study's plain folders in one table; the
    # same configuration named differently in the two studies is tabulated as one approximator
    curve, flat = tmp_path / "curve", tmp_path / "flat"
    for seed, outcomes in enumerate([[1, 1, 1, 0], [1, 1, 1, 1]]):
        _evaluation(curve / f"full__recommended__seed{seed}" / "dg" / "budget_030", outcomes, handover=False)
        cell = flat / f"noAdj__fast__seed{seed}"
        _evaluation(cell / "dg", [0, 0, 1, 1], handover=False)
        (cell / "run").mkdir(parents=True)
        (cell / "run" / "config.yaml").write_text("budget: 30\n")
    (flat / "noSim__fast__seed0" / "run").mkdir(parents=True)  # a run to another budget is not read
    (flat / "noSim__fast__seed0" / "run" / "config.yaml").write_text("budget: 10\n")
    _evaluation(flat / "noSim__fast__seed0" / "dg", [0, 0, 0, 0], handover=False)
    cmd = [sys.executable, str(ROOT / "scripts" / "seed_table.py"), str(curve), str(flat), "--budget", "30",
           "--reference", "full", "--alias", "recommended=fast"]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    assert "| full x fast | 75.0, 100.0 (seeds 0, 1) |" in out and "| noAdj x fast | 50.0, 50.0 (seeds 0, 1) |" in out
    assert "| noAdj x fast | -37.5 |" in out and "noSim" not in out and "recommended" not in out
    bad = subprocess.run([*cmd[:-1], "recommended"], capture_output=True, text=True)
    assert bad.returncode == 2 and "--alias takes NAME=AS" in bad.stderr
