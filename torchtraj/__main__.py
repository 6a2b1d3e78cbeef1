"""``python -m torchtraj ...``: the same as the ``torchtraj`` command."""

from torchtraj.console import main

main()
