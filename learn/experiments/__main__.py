"""``python -m learn.experiments``: see :mod:`learn.experiments.cli`."""

import sys

from learn.experiments.cli import main

if __name__ == "__main__":
    sys.exit(main())
