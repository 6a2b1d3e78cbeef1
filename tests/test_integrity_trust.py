"""Nothing executable in a run directory (issue 14, item 1): checkpoints and approximator files
load with ``weights_only=True``; a stored class path is checked before it is imported."""

import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import torchtraj
from approximators import Approximator, ExactGP, KeepAll
from torchtraj.errors import StoreError
from torchtraj.learning import HermiteSimpson, LearningLoop
from torchtraj.strategies import HaltonStrategy
from torchtraj.systems import DoubleIntegrator

ROOT = Path(__file__).resolve().parents[1]
OLD_RUN = ROOT / "results" / "paper" / "full__gp__seed0" / "run"


def _touch(path):  # what a forged pickle calls; harmless, and visible as a file
    Path(path).write_text("code from the file ran")


class _Forged:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return _touch, (self.marker,)


def _tiny_loop(run_dir, budget=1):
    return LearningLoop(DoubleIntegrator(), ExactGP(max_iter=20, warm_max_iter=10), [HaltonStrategy()], run_dir,
                        solver=HermiteSimpson(intervals=10), budget=budget, progress=False, logger="none")


def _fitted_gp(**kw):
    gp = ExactGP(max_iter=20, **kw)
    x = torch.linspace(-1, 1, 12, dtype=torch.float64).reshape(6, 2)
    gp.fit(x, x[:, :1] ** 2)
    return gp


def test_forged_checkpoint_is_refused_and_its_code_does_not_run(tmp_path):
    run, marker = tmp_path / "run", tmp_path / "marker.txt"
    run.mkdir()
    torch.save({"fingerprint": "x", "attempt": 1, "payload": _Forged(marker)}, run / "checkpoint.pt")
    with pytest.raises(StoreError, match=r"checkpoint\.pt.*(refused|unreadable)"):
        _tiny_loop(run).run()
    assert not marker.exists()


def test_forged_approximator_file_is_refused_and_its_code_does_not_run(tmp_path):
    marker = tmp_path / "marker.txt"
    state = {**_fitted_gp().state_dict(), "version": 1, "model": _Forged(marker)}
    torch.save(state, tmp_path / "approximator.pt")
    with pytest.raises(StoreError, match="approximator.pt"):
        Approximator.load(tmp_path / "approximator.pt")
    assert not marker.exists()


def _load_in_subprocess(paths: list[Path]) -> subprocess.CompletedProcess:
    """Load each of ``paths`` in one fresh interpreter; prints IMPORTED if the module ``this`` got imported."""
    script = (f"import sys\nfrom approximators import Approximator\nfor path in {[str(p) for p in paths]!r}:\n"
              f"    try:\n        Approximator.load(path)\n    except Exception as exc:\n"
              f"        print(type(exc).__name__, exc)\n"
              f"print('IMPORTED' if 'this' in sys.modules else 'NOT IMPORTED')\n")
    env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(ROOT))}
    return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300)


def test_stored_class_paths_are_checked_before_they_are_imported(tmp_path):
    # version-1 states (no checksum) so that the class path is the only thing wrong with them
    state = {**_fitted_gp().state_dict(), "version": 1}
    torch.save({**state, "class_path": "this.Nope"}, tmp_path / "approximator.pt")
    nope_filter = {"class_path": "this.Nope", "init_args": {}}
    torch.save({**state, "config": {**state["config"], "data_filter": nope_filter}}, tmp_path / "filter.pt")
    out = _load_in_subprocess([tmp_path / "approximator.pt", tmp_path / "filter.pt"]).stdout
    lines = out.splitlines()
    assert len(lines) == 3, out
    for line, name in zip(lines, ("approximator.pt", "filter.pt")):
        assert line.startswith("StoreError") and name in line and "'this.Nope' is not allowed" in line, line
    assert lines[2] == "NOT IMPORTED" and "Beautiful is better than ugly" not in out


OWN_BACKEND = "from approximators import ExactGP\n\n\nclass MyGP(ExactGP):\n    pass\n"


def test_user_classes_load_only_when_trusted_or_already_imported(tmp_path, monkeypatch):
    (tmp_path / "own_backend.py").write_text(OWN_BACKEND)
    monkeypatch.syspath_prepend(str(tmp_path))
    import own_backend

    own_backend.MyGP(max_iter=20).save(tmp_path / "mine.pt")
    script = (f"import sys\nsys.path.insert(0, {str(tmp_path)!r})\nfrom approximators import Approximator\n"
              f"path = {str(tmp_path / 'mine.pt')!r}\n"
              "for trusted in ([], ['own_backend.MyGP'], []):  # refused, trusted, then already imported\n"
              "    try:\n        kind = type(Approximator.load(path, trusted_classes=trusted)).__name__\n"
              "    except Exception as exc:\n        kind = type(exc).__name__ + ' ' + str(exc)\n"
              "    print(kind, '|', 'own_backend' in sys.modules)\n")
    env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(ROOT))}
    env.pop("TORCHTRAJ_TRUSTED_CLASSES", None)

    def load(**extra):
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env={**env, **extra},
                             timeout=300)
        return out.stdout.strip().splitlines()

    refused, trusted, imported = load()
    assert refused.startswith("StoreError") and "own_backend.MyGP" in refused
    assert "TORCHTRAJ_TRUSTED_CLASSES" in refused and refused.endswith("| False")  # refused before import
    assert trusted == imported == "MyGP | True"  # a module the process imported itself runs nothing new
    assert load(TORCHTRAJ_TRUSTED_CLASSES="own_backend.MyGP, other.Class")[0] == "MyGP | True"


def test_builtin_filters_load_and_approximator_files_hold_plain_data(tmp_path):
    gp = _fitted_gp(data_filter=KeepAll())
    path = gp.save(tmp_path / "gp.pt")
    state = torch.load(path, weights_only=True)  # plain data and tensors only
    assert state["version"] == 2 and len(state["sha256"]) == 64
    loaded = Approximator.load(path)
    assert isinstance(loaded.data_filter, KeepAll)
    x = torch.tensor([[0.1, 0.2]], dtype=torch.float64)
    assert torch.equal(loaded.predict_mean(x), gp.predict_mean(x))


def test_checkpoint_holds_plain_data_and_rng_states_round_trip(tmp_path):
    from torchtraj.learning.loop import _rng_state, _set_rng_state

    torch.manual_seed(3), np.random.seed(4), random.seed(5)
    np.random.standard_normal()  # leaves a cached Gaussian in numpy's legacy state
    saved = _rng_state()
    torch.save(saved, tmp_path / "rng.pt")
    expected = (torch.rand(3), np.random.standard_normal(3), [random.random() for _ in range(3)])
    _set_rng_state(torch.load(tmp_path / "rng.pt", weights_only=True))
    assert torch.equal(torch.rand(3), expected[0])
    np.testing.assert_array_equal(np.random.standard_normal(3), expected[1])
    assert [random.random() for _ in range(3)] == expected[2]

    run = tmp_path / "run"
    _tiny_loop(run).run()
    torch.load(run / "checkpoint.pt", weights_only=True)


@pytest.mark.skipif(not OLD_RUN.is_dir(), reason="needs the study results of torchtraj 0.1.0")
def test_old_runs_still_give_their_policy_and_refuse_to_resume_clearly(tmp_path):
    policy = torchtraj.load_policy(OLD_RUN)  # run.json without a checksum, version-1 approximator.pt
    u = policy(torch.zeros(2, policy.system.n_x, dtype=torch.float64))
    assert u.shape == (2, policy.system.n_u) and bool(torch.isfinite(u).all())
    run = tmp_path / "old"
    run.mkdir()
    shutil.copy(OLD_RUN / "checkpoint.pt", run / "checkpoint.pt")  # numpy RNG tuples: not plain data
    with pytest.raises(StoreError, match=r"checkpoint\.pt.*cannot be resumed: start a new run directory"):
        _tiny_loop(run).run()


def test_a_system_class_path_in_run_json_is_checked_before_it_is_imported(tmp_path):
    from torchtraj.io import json_with_digest

    run = tmp_path / "run"
    _tiny_loop(run).run()
    info = json.loads((run / "run.json").read_text())
    forged = {**info, "system": {"class_path": "this.Nope", "init_args": {}}}
    (run / "run.json").write_bytes(json_with_digest(forged))  # a valid checksum: only the class is wrong
    script = (f"import sys, torchtraj\ntry:\n    torchtraj.load_policy({str(run)!r})\nexcept Exception as exc:\n"
              f"    print(type(exc).__name__, exc)\nprint('IMPORTED' if 'this' in sys.modules else 'NOT IMPORTED')\n")
    env = {**os.environ, "PYTHONPATH": os.environ.get("PYTHONPATH", str(ROOT))}
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300).stdout
    assert out.startswith("StoreError") and "'this.Nope' is not a built-in system" in out, out
    assert out.splitlines()[-1] == "NOT IMPORTED" and "Beautiful is better than ugly" not in out
