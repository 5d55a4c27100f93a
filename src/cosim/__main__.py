"""``python -m cosim``: the command line (see :mod:`cosim.cli`)."""
from .cli import main

main()
