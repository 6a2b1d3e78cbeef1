"""The torchtraj CLI: every shipped config instantiates; bad configs fail before any work, naming the key."""

from pathlib import Path

import pytest

from approximators import DeepEnsemble, ExactGP, MCDropoutMLP
from torchtraj.cli import TorchTrajCLI
from torchtraj.strategies import AdjointStrategy, GoalBallStrategy, HaltonStrategy
from torchtraj.systems import ManutecR3

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
BASE = CONFIGS / "manutec_r3_gp.yaml"


def subcommand_for(path: Path) -> list[str]:
    """The argument list that uses ``path``: overlays are composed with the base config."""
    folder = path.parent.name
    if folder == "study":
        return ["report" if path.stem.endswith("_report") else "study", "--config", str(path)]
    if "scenarios" in path.parts:
        return ["fit", "--config", str(BASE), "--config", str(path)]
    if folder == "handover":  # hand-over settings, named by a fit config
        return ["fit", "--config", str(BASE), "--handover", str(path)]
    if folder in ("testsets", "evaluate", "robustness"):
        return [{"testsets": "testset", "evaluate": "evaluate", "robustness": "robustness"}[folder],
                "--config", str(path)]
    return ["fit", "--config", str(path)]


ALL_CONFIGS = sorted(CONFIGS.rglob("*.yaml"))


def test_configs_exist():
    names = {p.relative_to(CONFIGS).as_posix() for p in ALL_CONFIGS}
    for expected in ("manutec_r3_gp.yaml", "manutec_r3_mc_dropout.yaml", "manutec_r3_ensemble.yaml",
                     "scenarios/full.yaml", "scenarios/noAdj.yaml", "scenarios/noSens.yaml", "scenarios/noSim.yaml",
                     "scenarios/noHalt.yaml", "scenarios/previous.yaml"):
        assert expected in names


@pytest.mark.parametrize("path", ALL_CONFIGS, ids=lambda p: p.relative_to(CONFIGS).as_posix())
def test_every_config_instantiates(path):
    cli = TorchTrajCLI(args=subcommand_for(path), instantiate_only=True)
    assert cli.trainer is not None


def instantiate(*args):
    cli = TorchTrajCLI(args=["fit", *args], instantiate_only=True)
    return cli, cli.config_init["fit"]


def test_approximator_is_swapped_by_the_config_alone():
    kinds = {}
    for name, cls in (("gp", ExactGP), ("mc_dropout", MCDropoutMLP), ("ensemble", DeepEnsemble)):
        cli, init = instantiate("--config", str(CONFIGS / f"manutec_r3_{name}.yaml"))
        assert isinstance(cli.model, cls)
        assert isinstance(init["system"], ManutecR3)
        kinds[name] = [type(s).__name__ for s in init["strategies"]]
    assert kinds["gp"] == kinds["mc_dropout"] == kinds["ensemble"]


def test_overlays_compose():
    _, init = instantiate("--config", str(BASE), "--config", str(CONFIGS / "scenarios" / "noSens.yaml"))
    assert [s.name for s in init["strategies"]] == ["adjoint", "simulation", "halton"]
    _, init = instantiate("--config", str(BASE), "--config", str(CONFIGS / "scenarios" / "previous.yaml"))
    assert isinstance(init["strategies"][0], GoalBallStrategy) and isinstance(init["strategies"][1], AdjointStrategy)
    assert type(init["data_filter"]).__name__ == "DistanceFilter"


def test_command_line_overrides():
    cli, init = instantiate("--config", str(BASE), "--budget", "7", "--model.init_args.kernel", "matern52",
                            "--run.run_dir", "/tmp/elsewhere")
    assert init["budget"] == 7 and cli.trainer.run_dir == Path("/tmp/elsewhere")
    assert isinstance(init["strategies"][-1], HaltonStrategy)


@pytest.mark.parametrize("text, name", [
    ("budgett: 3\n", "budgett"),
    ("budget: many\n", "budget"),
    ("model:\n  class_path: approximators.ExactGP\n  init_args:\n    kernal: rbf\n", "kernal"),
    ("strategies:\n  - class_path: torchtraj.strategies.NoSuchStrategy\n", "NoSuchStrategy"),
    ("run:\n  run_dirr: x\n", "run_dirr"),
])
def test_bad_config_fails_before_work_naming_the_key(tmp_path, capsys, text, name):
    bad = tmp_path / "bad.yaml"
    bad.write_text(text)
    with pytest.raises(SystemExit) as exc:
        TorchTrajCLI(args=["fit", "--config", str(BASE), "--config", str(bad)], instantiate_only=True)
    assert exc.value.code != 0
    assert name in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_print_config_shows_the_resolved_config(capsys):
    with pytest.raises(SystemExit) as exc:
        TorchTrajCLI(args=["fit", "--config", str(BASE), "--print_config"], run=True)
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for key in ("class_path: approximators.ExactGP", "noise_lower", "class_path: torchtraj.strategies.HaltonStrategy",
                "intervals: 50", "budget: 30"):
        assert key in out


def test_executor_is_chosen_with_class_path(tmp_path):
    from torchtraj.parallel import RayExecutor

    overlay = tmp_path / "executor.yaml"
    overlay.write_text("executor:\n  class_path: torchtraj.parallel.RayExecutor\n  init_args: {workers: 3}\n")
    cli = TorchTrajCLI(args=["study", "--config", str(CONFIGS / "study" / "tiny.yaml"), "--config", str(overlay)],
                       instantiate_only=True)
    executor = cli.config_init["study"]["executor"]
    assert isinstance(executor, RayExecutor) and executor.workers == 3
    cli = TorchTrajCLI(args=["testset", "--config", str(CONFIGS / "testsets" / "quickstart.yaml")],
                       instantiate_only=True)
    assert cli.config_init["testset"]["executor"] == "process"  # names stay accepted


def test_the_run_seed_reaches_the_approximator_as_in_a_study_cell():
    from torchtraj import experiment

    fast = CONFIGS / "manutec_r3_fast.yaml"
    for seed in (0, 3):
        cli, _ = instantiate("--config", str(fast), "--seed_everything", str(seed))
        assert cli.model.seed == seed
        cell = experiment.load_fit_config([fast], seed=seed)
        assert cell.approximator.seed == seed  # what a study cell of this seed builds
    cli, _ = instantiate("--config", str(CONFIGS / "manutec_r3_mc_dropout.yaml"), "--seed_everything", "4")
    assert cli.model.seed == 4
