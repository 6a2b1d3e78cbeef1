"""Thread counts that results depend on.

Floating-point sums come out in a different order with another number of threads, and the
learning loop has knife-edge decisions downstream of them (a QR filter's pivot order, a GP
fit's L-BFGS path), so a run with 2 threads can drift away from the same run with 1 thread.
:func:`pinned_threads` fixes torch's intra-op threads and every BLAS / OpenMP pool
(through ``threadpoolctl``) for a block and restores them afterwards.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

from torchtraj.errors import ConfigError


@contextmanager
def pinned_threads(n: int | None) -> Iterator[None]:
    """Run the block with ``n`` torch threads and ``n`` BLAS/OpenMP threads (``None``: unchanged)."""
    if n is None:
        yield
        return
    if int(n) < 1:
        raise ConfigError(f"threads must be at least 1 (or None to leave them as they are), got {n}")
    # imported here: threadpoolctl sets KMP_DUPLICATE_LIB_OK when imported, and importing a torchtraj
    # module changes nothing in the process
    from threadpoolctl import threadpool_limits

    before = torch.get_num_threads()
    torch.set_num_threads(int(n))
    try:
        with threadpool_limits(limits=int(n)):
            yield
    finally:
        torch.set_num_threads(before)
