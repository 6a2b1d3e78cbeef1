"""Every Python block of README.md runs as written (in a directory holding a small run named as there)."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)


def test_the_readme_has_python_blocks():
    assert len(BLOCKS) >= 1


@pytest.fixture(scope="module")
def readme_dir(tmp_path_factory):
    """A working directory with ``runs/quickstart``: a tiny Manutec r3 run (two trajectories)."""
    from approximators import ExactGP
    from torchtraj import experiment
    from torchtraj.learning import HermiteSimpson
    from torchtraj.strategies import HaltonStrategy
    from torchtraj.systems import ManutecR3

    root = tmp_path_factory.mktemp("readme")
    experiment.fit(ManutecR3(), ExactGP(max_iter=20, warm_max_iter=10), [HaltonStrategy()],
                   root / "runs" / "quickstart", solver=HermiteSimpson(intervals=20), budget=2,
                   handover=ROOT / "configs" / "handover" / "manutec_r3_paper.yaml", progress=False, logger="none")
    return root


@pytest.mark.parametrize("index", range(len(BLOCKS)))
def test_readme_python_block_runs_as_written(index, readme_dir, monkeypatch, capsys):
    monkeypatch.chdir(readme_dir)
    namespace: dict = {}
    exec(compile(BLOCKS[index], f"README.md python block {index}", "exec"), namespace)  # noqa: S102
    if "closed_loop" in namespace:  # the policy block: a simulation Policy with the hand-over
        from torchtraj.simulation import SwitchedPolicy

        assert isinstance(namespace["closed_loop"], SwitchedPolicy)
    if "xdot" in namespace:
        assert tuple(namespace["xdot"].shape) == (10, 6)
