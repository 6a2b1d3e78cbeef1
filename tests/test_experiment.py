"""torchtraj.experiment: fit configs become objects without the command line; the seed reaches an
approximator only where its class takes one."""

from pathlib import Path

import pytest

from approximators import ExactGP
from torchtraj import experiment
from torchtraj.errors import ConfigError
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


class SeedlessGP(ExactGP):
    """An approximator whose constructor takes no seed (the study must not assume one)."""

    def __init__(self, max_iter: int = 20):
        super().__init__(max_iter=max_iter)


def test_the_seed_reaches_the_approximator_only_where_it_takes_one():
    seeded = experiment.load_fit_config([CONFIGS / "double_integrator_gp.yaml"], {"budget": 2}, seed=7)
    assert seeded.approximator.seed == 7 and seeded.seed == 7 and seeded.settings["budget"] == 2
    assert isinstance(seeded.settings["system"], DoubleIntegrator)
    seedless = experiment.load_fit_config(
        [CONFIGS / "double_integrator_gp.yaml",
         {"model": {"class_path": f"{__name__}.SeedlessGP", "init_args": {"max_iter": 5}}}], seed=7)
    assert type(seedless.approximator) is SeedlessGP and seedless.approximator.max_iter == 5
    assert seedless.seed == 7 and "seed: 7" not in seedless.text.split("model:")[1]


def test_overlays_replace_lists_and_merge_mappings():
    cfg = experiment.load_fit_config([CONFIGS / "manutec_r3_gp.yaml", CONFIGS / "scenarios" / "noSim.yaml"],
                                     {"system.init_args.load_mass": 2.0, "solver.init_args.intervals": 10})
    assert [type(s).__name__ for s in cfg.settings["strategies"]] == [
        "AdjointStrategy", "SensitivityStrategy", "HaltonStrategy"]
    assert cfg.settings["system"].load_mass == 2.0 and cfg.settings["solver"].intervals == 10
    assert cfg.approximator.lengthscale_lower == 0.5  # from the base config, kept


def test_bad_configs_and_arguments_fail_before_any_work(tmp_path):
    with pytest.raises(ConfigError):
        experiment.load_fit_config([CONFIGS / "double_integrator_gp.yaml"], {"no_such_key": 1})
    with pytest.raises(ConfigError, match="at least one"):
        experiment.fit(DoubleIntegrator(), ExactGP(), [], tmp_path / "run")
    with pytest.raises(ConfigError, match="system"):
        experiment.fit(None, ExactGP(), [HaltonStrategy()], tmp_path / "run")
    assert not (tmp_path / "run").exists()
