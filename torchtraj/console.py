"""The ``torchtraj`` console script: thread settings first, then the command line.

Kept free of heavy imports so that :func:`torchtraj.runtime.configure_threads` runs before
torch (and its OpenMP runtime) loads.
"""

from __future__ import annotations


def main(args=None) -> None:
    """Console entry point ``torchtraj`` (see :mod:`torchtraj.cli`)."""
    from torchtraj.runtime import configure_threads

    configure_threads()
    from torchtraj.cli import domain_errors
    from torchtraj.cli import main as cli_main

    with domain_errors():  # a torchtraj error: one line and exit status 2 (TORCHTRAJ_DEBUG=1: the traceback)
        cli_main(args)
