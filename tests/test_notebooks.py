"""Every notebook in notebooks/ is stored executed (its figures visible without running it, as
`bash scripts/notebooks.sh` writes it) and runs top to bottom in a kernel of this Python, without an
error; the run executes a copy in tmp_path, so the suite leaves the tree as it found it."""

import hashlib
import json
import os
import shutil
import sys
from pathlib import Path

import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
pytest.importorskip("ipykernel")

NOTEBOOKS = sorted((Path(__file__).resolve().parents[1] / "notebooks").glob("*.ipynb"))
KERNEL = "torchtraj-test"
TIMEOUT_S = 600  # per cell; the notebooks take seconds to tens of seconds in total


@pytest.fixture(scope="module")
def kernel_env(tmp_path_factory):
    """A kernelspec running *this* interpreter (so a fresh venv works without registering one)."""
    root = tmp_path_factory.mktemp("jupyter")
    spec = root / "kernels" / KERNEL
    spec.mkdir(parents=True)
    (spec / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "torchtraj tests", "language": "python",
        "env": {"MPLBACKEND": "Agg", "TQDM_DISABLE": "1"},
    }))
    return root


def test_there_are_notebooks():
    names = [p.name for p in NOTEBOOKS]
    assert "01_system_and_optimal_trajectory.ipynb" in names and "02_strategies.ipynb" in names
    assert "04_your_own_system.ipynb" in names


def test_notebooks_are_stored_with_outputs():
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        unrun = [i for i, c in enumerate(code) if c.execution_count is None]
        assert not unrun, f"{path.name}: cells {unrun} were not executed; run `bash scripts/notebooks.sh`"
        counts = [c.execution_count for c in code]
        assert counts == sorted(counts), f"{path.name}: cells executed out of order {counts}"
        outputs = [o for c in code for o in c.outputs]
        assert not [o for o in outputs if o.output_type == "error"], f"{path.name}: stored with an error"
        assert sum("image/png" in o.get("data", {}) for o in outputs) > 0, f"{path.name}: no figure stored"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs(path, kernel_env, tmp_path, monkeypatch):
    monkeypatch.setenv("JUPYTER_PATH", str(kernel_env))
    monkeypatch.setenv("TORCHTRAJ_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("TORCHTRAJ_NOTEBOOK_BUDGET", "3")  # 04: a tiny learning run
    monkeypatch.setenv("TORCHTRAJ_NOTEBOOK_TESTSET", "3")
    stored = hashlib.sha256(path.read_bytes()).hexdigest()
    copy = tmp_path / path.name
    shutil.copy(path, copy)
    nb = nbformat.read(copy, as_version=4)
    # first, prove the kernel is this interpreter (its packages, this checkout)
    check = (f"import sys, os\nassert sys.executable == {sys.executable!r}, sys.executable\n"
             f"assert sys.prefix == {sys.prefix!r}, sys.prefix\n")
    nb.cells.insert(0, nbformat.v4.new_code_cell(check))
    client = nbclient.NotebookClient(nb, kernel_name=KERNEL, timeout=TIMEOUT_S,
                                     resources={"metadata": {"path": str(tmp_path)}})
    try:
        client.execute()
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell failed\n{exc}")
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs if o.output_type == "error"]
    assert not errors
    images = sum("image/png" in o.get("data", {}) for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert images > 0, f"{path.name} drew no figure"
    nbformat.write(nb, copy)
    assert hashlib.sha256(path.read_bytes()).hexdigest() == stored  # the stored notebook is untouched
    if os.environ.get("TORCHTRAJ_KEEP_EXECUTED"):  # for looking at the figures: a folder to write into
        nbformat.write(nb, Path(os.environ["TORCHTRAJ_KEEP_EXECUTED"]) / path.name)
