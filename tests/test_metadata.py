"""The package's metadata: one version source, a LICENSE the metadata names, a changelog and a
citation file at the current version, `torchtraj --version`."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

import torchtraj
from torchtraj.version import __version__

tomllib = pytest.importorskip("tomllib")  # Python 3.11+

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_the_version_has_one_source():
    project = PYPROJECT["project"]
    assert "version" not in project and "version" in project["dynamic"]
    assert PYPROJECT["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "torchtraj.version.__version__"}
    assert torchtraj.__version__ == __version__
    assert re.fullmatch(r"\d+\.\d+\.\d+", __version__)


def test_license_file_and_expression():
    project = PYPROJECT["project"]
    assert project["license"] == "MIT" and project["license-files"] == ["LICENSE"]
    text = (ROOT / "LICENSE").read_text()
    assert text.startswith("MIT License") and "the torchtraj developers" in text
    assert project["authors"] and project["classifiers"]
    assert not any(c.startswith("License ::") for c in project["classifiers"])  # PEP 639: the expression only
    requires = PYPROJECT["build-system"]["requires"]
    assert any(re.fullmatch(r"setuptools>=(\d+)", r) and int(r.split(">=")[1]) >= 77 for r in requires)


def test_changelog_and_citation_at_the_current_version():
    headings = re.findall(r"^## (\S+)", (ROOT / "CHANGELOG.md").read_text(), flags=re.M)
    assert headings[0] == __version__ and "0.1.0" in headings
    citation = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert citation["cff-version"] == "1.2.0" and citation["type"] == "software"
    assert str(citation["version"]) == __version__ and citation["license"] == "MIT"
    assert any("Start State Selection" in ref["title"] for ref in citation["references"])


def test_torchtraj_version(capsys):
    from torchtraj.cli import TorchTrajCLI

    with pytest.raises(SystemExit) as exc:
        TorchTrajCLI(args=["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"torchtraj {__version__}"
