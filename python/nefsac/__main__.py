"""``python -m nefsac``: the ``nefsac`` command line (see :mod:`nefsac.cli`)."""
import sys

from .cli import main

sys.exit(main())
