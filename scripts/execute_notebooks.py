"""Execute the notebooks in notebooks/ top to bottom and store them with their outputs.

    python scripts/execute_notebooks.py                 # all of notebooks/*.ipynb
    python scripts/execute_notebooks.py notebooks/02_strategies.ipynb

The kernel is this interpreter (a kernelspec in a temporary JUPYTER_PATH), figures use the Agg
backend, progress bars are off and what the notebooks write goes to a temporary
TORCHTRAJ_NOTEBOOK_OUT, so the tree only changes in the notebooks themselves.
"""

from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path

import nbclient
import nbformat

ROOT = Path(__file__).resolve().parents[1]
KERNEL = "torchtraj-notebooks"


def main(paths: list[str]) -> int:
    notebooks = [Path(p) for p in paths] or sorted((ROOT / "notebooks").glob("*.ipynb"))
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "jupyter" / "kernels" / KERNEL
        spec.mkdir(parents=True)
        (spec / "kernel.json").write_text(json.dumps({
            "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "torchtraj", "language": "python",
            "env": {"MPLBACKEND": "Agg", "TQDM_DISABLE": "1", "PYTHONPATH": str(ROOT)},
        }))
        os.environ["JUPYTER_PATH"] = str(Path(tmp) / "jupyter")
        os.environ["TORCHTRAJ_NOTEBOOK_OUT"] = str(Path(tmp) / "out")
        os.environ.setdefault("TORCHTRAJ_NOTEBOOK_BUDGET", "3")  # 04: a tiny learning run, seconds not minutes
        os.environ.setdefault("TORCHTRAJ_NOTEBOOK_TESTSET", "3")
        for path in notebooks:
            start = time.perf_counter()
            nb = nbformat.read(path, as_version=4)
            client = nbclient.NotebookClient(nb, kernel_name=KERNEL, timeout=900,
                                             resources={"metadata": {"path": str(path.parent.resolve())}})
            client.execute()
            nb.metadata.pop("widgets", None)
            nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
            nbformat.write(nb, path)
            print(f"{path}: executed in {time.perf_counter() - start:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
