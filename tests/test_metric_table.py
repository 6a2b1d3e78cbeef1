"""The metric table is the one source of metric names: the evaluation's table has its columns, every
summary, report, curve and validation key is one of its metrics, and no other module lists them."""

from __future__ import annotations

import ast
import json
import typing
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from tests.test_evaluation import K_DI, di_cases
from torchtraj.errors import ConfigError
from torchtraj.evaluation import evaluate_cases
from torchtraj.evaluation import metric_table as T
from torchtraj.evaluation import metrics as M
from torchtraj.simulation import LinearFeedback
from torchtraj.systems import DoubleIntegrator

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    system = DoubleIntegrator()
    policy = LinearFeedback(K_DI, [0.0, 0.0], [0.0], control_box=system.control_box)
    return evaluate_cases(policy, di_cases(), system, n_grid=101, nmse_points=20, progress=False)[0]


def names(view: str) -> list[str]:
    return [m.name for m in T.view(view)]


def test_the_evaluation_writes_the_table_columns_and_summaries_only_its_metrics(table):
    assert list(table.columns) == [c.name for c in T.COLUMNS]
    summary = M.summarize(table)
    assert list(summary["overall"]) == names("summary")
    assert all(list(block) == names("summary") for block in summary["groups"].values())
    assert summary["overall"]["successes"] == 2 and summary["overall"]["success_rate"] == pytest.approx(2 / 3)
    assert summary["overall"]["final_distance"] == T.distribution(table["final_distance"])


def test_stored_summaries_hold_only_metrics_of_the_table():
    stored = sorted(ROOT.glob("results/*/*/*/summary.json"))[:20]
    if not stored:
        pytest.skip("no stored evaluations under results/")
    for path in stored:
        overall = json.loads(path.read_text())["overall"]
        assert list(overall) == [n for n in names("summary") if n in overall], path


def test_each_view_reduces_its_columns_as_the_table_says(table):
    success, reached = table["success"].to_numpy(), table["reached"].to_numpy()
    distance = table["final_distance"].to_numpy()
    assert T.values("curve", table) == {"n": 3, "success": 100 * success.mean(), "reached": 100 * reached.mean(),
                                        "median_final_distance": float(np.median(distance))}
    assert T.values("validation", table) == {"success": success.mean(), "median_final_distance":
                                             float(np.median(distance)), "n": 3}
    assert T.values("robustness", table)["events"] == {"reached_goal": 2, "left_box": 1}
    assert [m.heading for m in T.view("report")] == ["successes", "reached", "median final distance",
                                                     "median end-time ratio", "median NMSE", "median cost ratio"]
    # an empty table: rates and medians are NaN (None in summary.json), counts 0
    empty = table.iloc[:0]
    assert T.values("curve", empty)["n"] == 0 and np.isnan(T.values("curve", empty)["success"])
    assert M.summarize(empty)["overall"]["success_rate"] is None
    assert np.isnan(T.values("validation", table.assign(final_distance=np.nan))["median_final_distance"])


def test_every_metric_is_well_formed():
    columns = {c.name for c in T.COLUMNS}
    assert len(columns) == len(T.COLUMNS)
    for view, metrics in T.VIEWS.items():
        assert len({m.name for m in metrics}) == len(metrics), view  # a key once per file
    for m in T.METRICS:
        assert m.column in columns and m.summary in T.SUMMARIES and m.description and m.unit is not None
        assert m.higher_is_better in (True, False, None)
    assert T.view("curve")[1].unit == "% of test starts" and T.view("summary")[4].unit == "state norm"
    assert T.view("summary")[1].higher_is_better is True and T.view("report")[2].higher_is_better is False
    with pytest.raises(ConfigError, match="unknown metric view"):
        T.view("nope")
    with pytest.raises(ConfigError, match="unknown per-trajectory column"):
        T.Metric("x", "nope", "median", "?")
    with pytest.raises(ConfigError, match="unknown summary"):
        T.Metric("x", "nmse", "mode", "?")


def test_a_row_with_other_columns_than_the_table_is_refused(table):
    rows = table.to_dict("records")
    assert T.case_table(rows).equals(table)
    with pytest.raises(ConfigError, match=r"missing \['nmse'\], unknown \['nmse_typo'\]"):
        T.case_table([{("nmse_typo" if k == "nmse" else k): v for k, v in rows[0].items()}])


def test_consumers_read_the_table():
    from torchtraj.cli import Workbench
    from torchtraj.evaluation.robustness import TABLE_COLUMNS
    from torchtraj.study.curves import CURVE_METRICS
    from torchtraj.study.report import RUN_METRICS

    assert CURVE_METRICS == {"success": "successes [% of test starts]", "reached": "reached 1e-3 [% of test starts]"}
    assert RUN_METRICS == T.view("report") and TABLE_COLUMNS[4:] == tuple(names("robustness"))
    metric = typing.get_type_hints(Workbench.curve)["metric"]  # the CLI's choices: a type, checked here
    assert typing.get_args(metric) == tuple(CURVE_METRICS)


def _metric_words() -> set[str]:
    words = {m.name for m in T.METRICS} | {m.heading for m in T.METRICS}
    return (words | {m.column for m in T.METRICS if m.summary != "size"}) - {"key", "event"}


def _listed(node: ast.AST, words: set[str]) -> set[str]:
    """The metric names a literal tuple, list or set of strings (or a dict of them to constants or lambdas,
    a table of labels or reductions) spells out."""
    if isinstance(node, ast.Dict) and all(isinstance(v, (ast.Constant, ast.Lambda, ast.Tuple)) for v in node.values):
        items = node.keys
    elif isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        items = node.elts
    else:
        return set()
    strings = [e.value for e in items if isinstance(e, ast.Constant) and isinstance(e.value, str)]
    return set(strings) & words if len(strings) == len(items) else set()


def _skipped(tree: ast.AST) -> set[int]:
    """Nodes that are no list of metrics: ``__all__`` (function names) and annotations (types)."""
    skip = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Assign) and any(getattr(t, "id", "") == "__all__" for t in node.targets):
            skip |= {id(n) for n in ast.walk(node.value)}
        annotations = [a.annotation for a in getattr(getattr(node, "args", None), "args", []) if a.annotation]
        annotations += [a.annotation for a in getattr(getattr(node, "args", None), "kwonlyargs", []) if a.annotation]
        for annotation in annotations:
            skip |= {id(n) for n in ast.walk(annotation)}
    return skip


def test_no_other_module_lists_metric_names():
    words = _metric_words()
    found = []
    for path in sorted((ROOT / "torchtraj").rglob("*.py")):
        if path.name == "metric_table.py":
            continue
        tree = ast.parse(path.read_text())
        skip = _skipped(tree)
        found += [f"{path.relative_to(ROOT)}:{node.lineno} {sorted(hit)}" for node in ast.walk(tree)
                  if id(node) not in skip and len(hit := _listed(node, words)) >= 2]
    assert not found, "metric names listed outside torchtraj/evaluation/metric_table.py:\n" + "\n".join(found)
    assert _listed(ast.parse('("successes", "median NMSE")').body[0].value, words)  # the scan sees a list
