"""Shipped configurations: found by name from any directory, listed and copied; the files a config
names are found next to it (or among the shipped files), and RUN_DIR/config.yaml holds them resolved,
so that `torchtraj fit --config RUN_DIR/config.yaml` replays the run from another directory."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from torchtraj import configfiles
from torchtraj.cli import TorchTrajCLI, main
from torchtraj.errors import ConfigError
from torchtraj.simulation import Handover

ROOT = Path(__file__).resolve().parents[1]


def test_every_repository_config_is_shipped():
    folder = ROOT / "configs"
    repo = sorted(p.relative_to(folder).with_suffix("").as_posix() for p in folder.rglob("*.yaml"))
    assert configfiles.list_configs() == repo
    assert (configfiles.CONFIG_DIR / "manutec_r3_fast.yaml").read_bytes() == \
        (ROOT / "configs" / "manutec_r3_fast.yaml").read_bytes()


def test_names_find_the_shipped_files(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    shipped = configfiles.CONFIG_DIR / "evaluate" / "quickstart.yaml"
    for name in ("evaluate/quickstart", "evaluate/quickstart.yaml", "configs/evaluate/quickstart.yaml"):
        assert configfiles.find_config(name) == shipped, name
    assert configfiles.find_config("no_such_config") is None
    assert configfiles.find_config("../configs/manutec_r3") is None
    (tmp_path / "manutec_r3_fast.yaml").write_text("budget: 1\n")  # a file of that name wins
    assert configfiles.find_config("manutec_r3_fast.yaml") == Path("manutec_r3_fast.yaml")


def test_configs_list_and_copy(tmp_path, capsys):
    main(["configs", "list"])
    listed = capsys.readouterr().out.split()
    assert "manutec_r3_fast" in listed and "handover/manutec_r3_paper" in listed
    main(["configs", "copy", "manutec_r3_fast", str(tmp_path / "mine")])
    copy = tmp_path / "mine" / "manutec_r3_fast.yaml"
    assert copy.read_text() == (ROOT / "configs" / "manutec_r3_fast.yaml").read_text()
    assert str(copy) in capsys.readouterr().out
    with pytest.raises(ConfigError, match="exists"):
        configfiles.copy_config("manutec_r3_fast", tmp_path / "mine")
    with pytest.raises(ConfigError, match="torchtraj configs list"):
        configfiles.copy_config("nope", tmp_path)


def test_a_packaged_fit_config_by_name_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    cli = TorchTrajCLI(args=["fit", "--config", "manutec_r3_fast"], instantiate_only=True)
    paper = yaml.safe_load((ROOT / "configs" / "handover" / "manutec_r3_paper.yaml").read_text())
    assert cli.config_init["fit"]["handover"] == Handover.from_dict(paper)


def test_references_resolve_against_the_config_folder(tmp_path, monkeypatch):
    own = tmp_path / "project"
    own.mkdir()
    (own / "near_goal.yaml").write_text("c_in: 0.05\nc_out: 0.2\n")
    (own / "fit.yaml").write_text("handover: near_goal.yaml\n")
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cli = TorchTrajCLI(args=["fit", "--config", "double_integrator_gp", "--config", str(own / "fit.yaml")],
                       instantiate_only=True)
    assert cli.config_init["fit"]["handover"] == Handover(c_in=0.05, c_out=0.2)
    from torchtraj.experiment import load_fit_config

    config = load_fit_config([configfiles.find_config("double_integrator_gp"), own / "fit.yaml"])
    assert config.settings["handover"] == Handover(c_in=0.05, c_out=0.2)
    assert Handover.from_dict(yaml.safe_load(config.text)["handover"]) == Handover(c_in=0.05, c_out=0.2)
    (own / "bad.yaml").write_text("handover: missing.yaml\n")
    with pytest.raises(ConfigError, match="handover: missing.yaml does not exist"):
        TorchTrajCLI(args=["fit", "--config", "double_integrator_gp", "--config", str(own / "bad.yaml")],
                     instantiate_only=True)
    with pytest.raises(ConfigError, match="handover: missing.yaml does not exist"):
        load_fit_config([configfiles.find_config("double_integrator_gp"), own / "bad.yaml"])


def test_run_dir_config_replays_from_another_directory(tmp_path, monkeypatch):
    own = tmp_path / "project"
    own.mkdir()
    (own / "near_goal.yaml").write_text("c_in: 0.05\nc_out: 0.2\n")
    (own / "tiny.yaml").write_text("handover: near_goal.yaml\nbudget: 2\nmodel:\n  class_path: approximators.ExactGP\n"
                                   "  init_args: {max_iter: 5, warm_max_iter: 2}\n")
    first = tmp_path / "first"
    first.mkdir()
    monkeypatch.chdir(first)
    args = ["fit", "--config", "double_integrator_gp", "--config", str(own / "tiny.yaml"),
            "--run.run_dir", "runs/a", "--run.progress", "false", "--run.logger", "none"]
    TorchTrajCLI(args=args)
    saved = first / "runs" / "a" / "config.yaml"
    stored = yaml.safe_load(saved.read_text())
    assert Handover.from_dict(stored["handover"]) == Handover(c_in=0.05, c_out=0.2) and stored["budget"] == 2
    second = tmp_path / "second"
    second.mkdir()
    monkeypatch.chdir(second)
    (own / "near_goal.yaml").unlink()  # the stored config does not need it any more
    cli = TorchTrajCLI(args=["fit", "--config", str(saved), "--run.run_dir", "runs/b"])
    assert cli.config_init["fit"]["handover"] == Handover(c_in=0.05, c_out=0.2)
    replay = yaml.safe_load((second / "runs" / "b" / "config.yaml").read_text())
    assert {k: v for k, v in replay.items() if k != "run"} == {k: v for k, v in stored.items() if k != "run"}
    assert stored["handover"] == Handover(c_in=0.05, c_out=0.2).to_dict()
    import json

    info = [json.loads((d / "runs" / x / "run.json").read_text()) for d, x in ((first, "a"), (second, "b"))]
    assert info[0]["handover"] == info[1]["handover"]
