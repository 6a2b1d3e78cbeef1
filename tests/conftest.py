import os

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


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
