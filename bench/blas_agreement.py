"""Fit agreement across BLAS kernels and thread counts (see :mod:`forceopt.bench.blas` for the protocol).

    python bench/blas_agreement.py --n-clips 24 --noise-levels 3,5 --force-frame world   # prints one JSON object
"""

import sys

from forceopt.bench.blas import main

if __name__ == "__main__":
    sys.exit(main())
