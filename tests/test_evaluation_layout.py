"""One spelling of the budget folder: ``budget_010``; the unpadded folders of earlier learning curves
are still found, and nothing else in the package or the scripts spells the folder itself."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from torchtraj.errors import ConfigError
from torchtraj.evaluation.layout import budget_dir, budget_dir_name, budget_of

ROOT = Path(__file__).resolve().parents[1]


def test_the_name_is_zero_padded_and_reads_back():
    assert [budget_dir_name(k) for k in (1, 30, 100, 1000, np.int64(7))] == \
        ["budget_001", "budget_030", "budget_100", "budget_1000", "budget_007"]
    assert sorted(budget_dir_name(k) for k in (100, 20, 5)) == ["budget_005", "budget_020", "budget_100"]
    assert [budget_of(n) for n in ("budget_030", "budget_30", "budget_1000")] == [30, 30, 1000]
    assert [budget_of(n) for n in ("budget_", "budget_3a", "evaluation_budget_10", "run")] == [None] * 4
    for bad in (0, -1, 2.5, True, "5", None):
        with pytest.raises(ConfigError, match="budget must be an integer of at least 1"):
            budget_dir_name(bad)


def test_an_unpadded_folder_is_found_where_only_it_exists(tmp_path):
    assert budget_dir(tmp_path, 5) == tmp_path / "budget_005"  # nothing there yet: the one spelling
    (tmp_path / "budget_5").mkdir()
    assert budget_dir(tmp_path, 5) == tmp_path / "budget_5"
    (tmp_path / "budget_005").mkdir()
    assert budget_dir(tmp_path, 5) == tmp_path / "budget_005"
    (tmp_path / "budget_7").write_text("")  # a file is no evaluation folder
    assert budget_dir(tmp_path, 7) == tmp_path / "budget_007"


def test_a_study_evaluates_each_budget_into_the_one_spelling(tmp_path):
    from torchtraj.study.sweep import evaluation_dir

    assert evaluation_dir(tmp_path, "dg", 30) == tmp_path / "dg" / "budget_030"
    assert evaluation_dir(tmp_path, "dg") == tmp_path / "dg"


def test_results_on_disk_use_the_padded_spelling():
    found = sorted({p.name for p in ROOT.glob("results/*/*/*/budget_*") if p.is_dir()})
    if not found:
        pytest.skip("no learning-curve results under results/")
    assert all(budget_dir_name(budget_of(name)) == name for name in found), found


def test_no_other_module_spells_the_folder():
    spelled = re.compile(r"""f["']budget_\{""")
    offenders = [f"{p.relative_to(ROOT)}:{i}" for folder in ("torchtraj", "scripts")
                 for p in sorted((ROOT / folder).rglob("*.py")) if p.name != "layout.py"
                 for i, line in enumerate(p.read_text().splitlines(), 1) if spelled.search(line)]
    assert not offenders, offenders
