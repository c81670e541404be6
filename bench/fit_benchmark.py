"""Fit benchmark on the synthetic ``paper`` preset (see :mod:`forceopt.bench.fit` for the protocol).

    python bench/fit_benchmark.py --preset paper --n-clips 30 --jobs 2   # prints one JSON object
"""

import sys

from forceopt.bench.fit import main

if __name__ == "__main__":
    sys.exit(main())
