"""Benchmark scripts: ``python -m benchmarks.NAME --help``.

Importing the package limits BLAS to one thread for the whole run: on this project's
2-core machines threaded BLAS inside the many small dense kernels of the low-rank
solvers (thin QR, Galerkin products) and around sparse factorizations made them 5-50x
slower (../shared/FINDINGS.md; a thin QR of 4,966 x 60 took 0.20 s with two threads
and 0.03 s with one on a busy machine).  Set ``WAKECONTROL_BLAS_THREADS`` to override.
The thread counts are read from the environment when a BLAS library loads (OpenBLAS of
numpy and of scipy, MKL linked statically into py-mkl-pardiso), so they are set here
first; libraries loaded before this package are limited through threadpoolctl.
"""

import os

_threads = os.environ.get("WAKECONTROL_BLAS_THREADS", "1")
for _name in ("OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, _threads)

import numpy  # noqa: E402, F401  (load both BLAS libraries before limiting them)
import scipy.linalg  # noqa: E402, F401
from threadpoolctl import threadpool_limits  # noqa: E402

_blas_limit = threadpool_limits(int(_threads))
