"""Learning progress and logs of a run: Lightning loggers by shorthand or class_path, the run's
settings as hyperparameters, one log across resumes, validation every k attempts, the MLP's
epoch losses under the run, and the learning curve of one run from its saved approximators."""

from __future__ import annotations

import csv

import pytest
import yaml

from approximators import ExactGP, MCDropoutMLP
from torchtraj import experiment
from torchtraj.errors import ConfigError
from torchtraj.evaluation import learning_curve
from torchtraj.evaluation.progress import ValidationCallback
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.learning.loggers import make_logger
from torchtraj.strategies import AdjointStrategy, HaltonStrategy
from torchtraj.systems import DoubleIntegrator


def test_logger_by_shorthand_class_path_or_none(tmp_path):
    from lightning.pytorch.loggers import CSVLogger, TensorBoardLogger

    assert make_logger("none", tmp_path) is None and make_logger(None, tmp_path) is None
    csv_logger = make_logger("csv", tmp_path)
    assert isinstance(csv_logger, CSVLogger) and csv_logger.version == 0
    assert csv_logger.log_dir == str(tmp_path / "lightning_logs" / "version_0")
    tb = make_logger({"class_path": "lightning.pytorch.loggers.TensorBoardLogger",
                      "init_args": {"name": "tb"}}, tmp_path)
    assert isinstance(tb, TensorBoardLogger) and tb.log_dir == str(tmp_path / "tb" / "version_0")
    with pytest.raises(ConfigError, match="shorthand|one of"):
        make_logger("mlflow-ish", tmp_path)
    with pytest.raises(ConfigError, match="not a Logger"):
        make_logger({"class_path": "torchtraj.systems.DoubleIntegrator"}, tmp_path)
    with pytest.raises(ConfigError, match="CSVLogger"):
        make_logger({"class_path": "lightning.pytorch.loggers.CSVLogger", "init_args": {"no_such": 1}}, tmp_path)
    with pytest.raises(ConfigError, match="unknown keys"):
        make_logger({"class_path": "lightning.pytorch.loggers.CSVLogger", "init_arg": {}}, tmp_path)


@pytest.fixture(scope="module")
def testset(tmp_path_factory):
    out = tmp_path_factory.mktemp("testset") / "di"
    experiment.make_testset(DoubleIntegrator(), out, n_per_group=1, executor="serial", progress=False,
                            solver=HermiteSimpson(intervals=15))
    return out


def _loop(run_dir, budget, testset, **kw):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=40, warm_max_iter=15),
                        [AdjointStrategy(), HaltonStrategy(mu=0.3)], run_dir, solver=HermiteSimpson(intervals=15),
                        budget=budget, progress=False, logger="csv",
                        callbacks=[ValidationCallback({"testset": str(testset), "every": 2, "limit": 3})], **kw)


def _rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_validation_hparams_and_one_log_across_resumes(tmp_path, testset):
    run = tmp_path / "run"
    result = _loop(run, 3, testset).run()
    assert result.successes == 3
    logs = run / "lightning_logs"
    assert [p.name for p in logs.iterdir()] == ["version_0"]
    hparams = yaml.safe_load((logs / "version_0" / "hparams.yaml").read_text())
    assert hparams["budget"] == 3 and hparams["validation"]["every"] == 2
    assert hparams["approximator"]["class_path"].endswith("ExactGP")
    # validation after attempts 1 (every 2nd) and the last: in log.csv and in the logger's metrics
    log = _rows(run / "log.csv")
    validated = [int(r["attempt"]) for r in log if r.get("val_success")]
    assert validated == sorted({1, result.attempts - 1} | set(range(1, result.attempts, 2)))
    for r in log:
        if r.get("val_success"):
            assert 0.0 <= float(r["val_success"]) <= 1.0 and int(r["val_n"]) == 3
            assert float(r["val_median_final_distance"]) > 0
    metrics = _rows(logs / "version_0" / "metrics.csv")
    assert len(metrics) >= result.attempts and any(m.get("val_success") for m in metrics)
    # a resumed run with a larger budget appends to the same log
    more = _loop(run, 4, testset).run()
    assert more.successes == 4
    assert [p.name for p in logs.iterdir()] == ["version_0"]
    assert len(_rows(logs / "version_0" / "metrics.csv")) > len(metrics)

    # the learning curve of this run from its saved approximators (nothing retrained)
    table, figure = learning_curve(run, testset, [4, 1], tmp_path / "curve", limit=3, rtol=1e-6, atol=1e-8)
    assert list(table["budget"]) == [1, 4] and list(table["n"]) == [3, 3]
    assert table["success"].between(0, 100).all()
    assert figure.is_file() and figure.with_suffix(".pdf").is_file()
    assert (tmp_path / "curve" / "budget_001" / "per_trajectory.csv").is_file()
    summary = (tmp_path / "curve" / "budget_004" / "summary.json").stat().st_mtime_ns
    again, _ = learning_curve(run, testset, [1, 4], tmp_path / "curve", limit=3)
    assert again.equals(table)
    assert (tmp_path / "curve" / "budget_004" / "summary.json").stat().st_mtime_ns == summary  # reused
    with pytest.raises(ConfigError, match="never reached"):
        learning_curve(run, testset, [9], tmp_path / "curve")


def test_mlp_epoch_losses_are_stored_under_the_run(tmp_path):
    model = MCDropoutMLP(width=8, depth=1, max_epochs=6, patience=0, num_samples=4)
    LearningLoop(DoubleIntegrator(), model, [HaltonStrategy(mu=0.3)], tmp_path / "run",
                 solver=HermiteSimpson(intervals=15), budget=2, progress=False, logger="none").run()
    files = sorted((tmp_path / "run" / "fit_history").glob("attempt_*.csv"))
    assert [f.name for f in files] == ["attempt_0000.csv", "attempt_0001.csv"]
    rows = _rows(files[-1])
    assert [int(r["epoch"]) for r in rows] == list(range(6))
    assert all(float(r["train_loss"]) >= 0 and float(r["val_loss"]) >= 0 for r in rows)


def test_bad_validation_settings():
    from torchtraj.learning.progress import ValidationSettings

    with pytest.raises(ConfigError, match="every"):
        ValidationSettings.from_dict({"testset": "x", "every": 0})
    with pytest.raises(ConfigError, match="testsett"):
        ValidationSettings.from_dict({"testsett": "x"})


def test_a_callback_adds_numbers_and_changes_nothing_the_run_learns(tmp_path):
    """The loop's callback interface: numbers into each record (log.csv), settings into the hparams, the
    random-number state restored (the same trajectories as without it); something else is refused."""
    import numpy as np
    import torch

    from torchtraj.learning import LoopCallback

    class Noisy(LoopCallback):
        def __init__(self):
            self.seen = []

        def hparams(self):
            return {"noisy": {"draws": 3}}

        def on_iteration_end(self, state):
            self.seen.append((state.attempt, state.last, state.record["status"], state.run_dir))
            torch.rand(3), np.random.rand(3)  # draws that must not reach the run
            return {"noise": float(state.attempt)}

    def run(name, callbacks):
        LearningLoop(DoubleIntegrator(), ExactGP(max_iter=40, warm_max_iter=15), [HaltonStrategy(mu=0.3)],
                     tmp_path / name, solver=HermiteSimpson(intervals=15), budget=2, progress=False, logger="csv",
                     callbacks=callbacks).run()
        return _rows(tmp_path / name / "log.csv")

    noisy = Noisy()
    with_callback, without = run("with", [noisy]), run("without", [])
    assert [r["x_start"] for r in with_callback] == [r["x_start"] for r in without]
    assert [float(r["noise"]) for r in with_callback] == [0.0, 1.0] and "noise" not in without[0]
    assert [(a, last) for a, last, _, _ in noisy.seen] == [(0, False), (1, True)]
    assert noisy.seen[0][3] == tmp_path / "with"
    hparams = yaml.safe_load((tmp_path / "with" / "lightning_logs" / "version_0" / "hparams.yaml").read_text())
    assert hparams["noisy"] == {"draws": 3}
    with pytest.raises(ConfigError, match="on_iteration_end"):
        LearningLoop(DoubleIntegrator(), ExactGP(), [HaltonStrategy()], tmp_path / "bad", callbacks=[object()])
