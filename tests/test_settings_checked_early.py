"""The checks a fit used to make only after its run directory was written (issue 30, item 1): IPOPT
options, the accelerator (and the validation fraction) of a neural approximator, the validation
settings' test set.  Each is a typed error naming the setting, and no run directory is created."""

import json

import pytest
from lightning.pytorch.accelerators import AcceleratorRegistry

from approximators import MCDropoutMLP
from tests.test_integrity_settings import fit
from torchtraj.errors import ConfigError
from torchtraj.learning import HermiteSimpson, Radau
from torchtraj.ocp.ipopt import check_ipopt_options
from torchtraj.ocp.testsets import generate_testset


def refused(tmp_path, match: str, *extra, config: str = "double_integrator_gp.yaml") -> None:
    """``fit`` with ``extra`` ends in a ConfigError matching ``match`` before the run directory exists."""
    with pytest.raises(ConfigError, match=match):
        fit(tmp_path / "new", *extra, config=config)
    assert not (tmp_path / "new").exists()


# --- IPOPT options --------------------------------------------------------------------------
@pytest.mark.parametrize("options, match", [
    ({"bogus_option": 1}, r"^ipopt_options\.bogus_option: IPOPT has no option of this name"),
    ({"tol": -1.0}, r"^ipopt_options\.tol: -1\.0 is not a valid setting of this IPOPT option"),
    ({"mu_strategy": "nonsense"}, r"^ipopt_options\.mu_strategy: 'nonsense' is not a valid setting"),
    ({"max_iter": "many"}, r"^ipopt_options\.max_iter: 'many' has the wrong type for this IPOPT option"),
    ({"max_iter": [1]}, r"^ipopt_options\.max_iter: IPOPT options take a number or a string, got \[1\]"),
])
def test_ipopt_options_are_checked_by_ipopt_when_the_transcription_is_made(options, match):
    for make in (lambda: HermiteSimpson(ipopt_options=options), lambda: Radau(ipopt_options=options),
                 lambda: check_ipopt_options(options)):
        with pytest.raises(ConfigError, match=match):
            make()
    with pytest.raises(ConfigError, match=r"^ipopt_options must be a mapping"):
        check_ipopt_options(["tol", 1e-6])
    assert HermiteSimpson(ipopt_options={"max_iter": 50, "tol": 1e-6}).ipopt_options == {"max_iter": 50, "tol": 1e-6}


def test_a_bad_ipopt_option_stops_fit_before_the_run_directory_exists(tmp_path):
    for options, match in (({"bogus_option": 1}, r"^ipopt_options\.bogus_option: IPOPT has no option"),
                           ({"tol": -1.0}, r"^ipopt_options\.tol: -1\.0 is not a valid setting")):
        refused(tmp_path, match, "--solver.init_args.ipopt_options", json.dumps(options))


def test_a_bad_ipopt_option_stops_testset_before_the_store_exists(tmp_path):
    from torchtraj.ocp.testsets import generate_testset

    with pytest.raises(ConfigError, match=r"^ipopt_options\.bogus_option: IPOPT has no option"):
        generate_testset("distance_groups", tmp_path / "store", n_per_group=1, system="double_integrator",
                         ipopt_options={"bogus_option": 1}, executor="serial", progress=False)
    assert not (tmp_path / "store").exists()


# --- the accelerator and the validation fraction of a neural approximator ------------------
def _missing_accelerator() -> str:
    """An accelerator Lightning knows that this machine lacks (cuda on a machine without a GPU)."""
    return next(name for name in ("cuda", "mps", "tpu")
                if not AcceleratorRegistry[name]["accelerator"].is_available())


def test_an_accelerator_this_machine_lacks_stops_fit_before_the_run_directory_exists(tmp_path):
    missing = _missing_accelerator()
    refused(tmp_path, rf"^MCDropoutMLP: accelerator '{missing}' is not available on this machine; use 'auto'",
            "--model.init_args.accelerator", missing, config="double_integrator_mc_dropout.yaml")
    assert MCDropoutMLP(accelerator=missing).accelerator == missing  # a run trained there still loads here


@pytest.mark.parametrize("extra, match", [
    (["--model.init_args.accelerator", "warp"], r"^MCDropoutMLP: accelerator must be one of \['auto', 'cpu', "),
    (["--model.init_args.val_fraction", "1.0"], r"^MCDropoutMLP: val_fraction must lie in \[0, 1\), got 1\.0"),
    (["--model.init_args.val_fraction", "-0.1"], r"^MCDropoutMLP: val_fraction must lie in \[0, 1\), got -0\.1"),
])
def test_bad_neural_settings_are_refused_when_the_approximator_is_made(tmp_path, extra, match):
    refused(tmp_path, match, *extra, config="double_integrator_mc_dropout.yaml")


# --- the validation settings ----------------------------------------------------------------
@pytest.fixture(scope="module")
def di_testset(tmp_path_factory):
    out = tmp_path_factory.mktemp("early_testset") / "di"
    generate_testset(out=out, system="double_integrator", n_per_group=1, intervals=10, executor="serial",
                     progress=False)
    return out


def test_a_validation_testset_that_is_missing_or_of_another_goal_stops_fit_before_the_run_directory_exists(
        tmp_path, di_testset):
    missing = tmp_path / "missing"
    refused(tmp_path, r"^validation\.testset '.*missing' is not a directory; build it with `torchtraj testset`",
            "--validation", json.dumps({"testset": str(missing)}))
    (tmp_path / "empty").mkdir()
    refused(tmp_path, r"^validation\.testset: .*empty: not a trajectory store \(no manifest\.json\)",
            "--validation", json.dumps({"testset": str(tmp_path / "empty")}))
    refused(tmp_path, r"^testset .*di does not belong to this run \(validation\.testset\) \(another goal\)",
            "--validation", json.dumps({"testset": str(di_testset)}), "--problem", '{"x_goal": [0.5, 0.0]}')
    assert not missing.exists() and list((tmp_path / "empty").iterdir()) == []


def test_a_fit_with_a_matching_validation_testset_runs(tmp_path, di_testset):
    fit(tmp_path / "run", "--validation", json.dumps({"testset": str(di_testset), "every": 1, "limit": 1}))
    assert "val_success" in (tmp_path / "run" / "log.csv").read_text().splitlines()[0]
