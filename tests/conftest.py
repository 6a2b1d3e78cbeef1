import json
import math
import os
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before torch is imported (see torchtraj/__init__.py)

import matplotlib
import numpy as np
import pytest
import torch

matplotlib.use("Agg")
os.environ.setdefault("MPLBACKEND", "Agg")
# TORCHTRAJ_TEST_THREADS=1 keeps torch's thread pool unstarted, so that a process forked from the
# test process (mutmut's mutant workers, scripts/mutation.sh) does not deadlock in it
torch.set_num_threads(int(os.environ.get("TORCHTRAJ_TEST_THREADS", max(1, min(2, os.cpu_count() or 1)))))

DATA = os.path.join(os.path.dirname(__file__), "data")


def pytest_collection_modifyitems(config, items):
    """Under mutmut (``MUTANT_UNDER_TEST`` set; scripts/mutation.sh) the fastest tests run first, by the
    durations mutmut measured (``mutmut-stats.json`` in its working directory): with ``-x`` a mutant
    that a quick test kills then costs that test, not the slow ones collected before it.

    ``TORCHTRAJ_MUTATION_MAX_TEST_S`` (optional) leaves out the tests that took longer than that many
    seconds when a mutant runs (never in mutmut's own clean and timing runs): a quicker, stricter run
    whose survivors may still be killed by a slow test (check them by hand)."""
    stats = Path("mutmut-stats.json")
    if not os.environ.get("MUTANT_UNDER_TEST") or not stats.is_file():
        return
    duration = json.loads(stats.read_text()).get("duration_by_test", {})
    items.sort(key=lambda item: duration.get(item.nodeid, math.inf))
    limit = os.environ.get("TORCHTRAJ_MUTATION_MAX_TEST_S")
    if limit and "__mutmut_" in os.environ["MUTANT_UNDER_TEST"]:
        # sorted by duration, the slow tests are the tail; the fastest always runs ("no tests ran"
        # would count as killed)
        keep = max(1, sum(duration.get(item.nodeid, math.inf) <= float(limit) for item in items))
        config.hook.pytest_deselected(items=items[keep:])
        del items[keep:]


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
