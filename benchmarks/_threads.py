"""BLAS threads of a benchmark run: ``--threads N`` (default 1), set in each ``main``.

The libraries (:mod:`lowrank`, :mod:`fem`) run with whatever thread settings their
caller made, and importing :mod:`benchmarks` changes none; a script's ``main`` sets
them for its run.  One thread is the default because on 2 shared cores threaded BLAS
made the sparse solves and the small dense kernels of the low-rank solvers (thin QR,
Galerkin products) 5-50x slower: a thin QR of 4,966 x 60 took 0.20 s with two threads
and 0.03 s with one on a busy machine.

What a limit reaches:

- OpenBLAS of NumPy and of SciPy in this process, through threadpoolctl (it works on
  libraries already loaded).  OpenBLAS uses at most one thread per core.
- Processes started inside it: ``OPENBLAS_NUM_THREADS``, ``OMP_NUM_THREADS`` and
  ``MKL_NUM_THREADS`` are set, so a spawned child's BLAS loads with the limit (a forked
  child inherits this process's state); pools also pass `limit_worker_threads` as their
  initializer.
- Not MKL inside py-mkl-pardiso: the binding (0.0.6) links MKL's sequential layer, so
  PARDISO runs on one thread whatever the limit (``msglvl=1`` reports one OpenMP thread
  with ``MKL_NUM_THREADS=2`` on two cores).
- Not numba's parallel kernels (`lowrank._kernels`), which run with numba's own
  thread count (``NUMBA_NUM_THREADS``).
"""

from __future__ import annotations

import argparse
import contextlib
import os

from threadpoolctl import threadpool_limits

__all__ = [
    "WORKERS_PER_CORE",
    "add_threads_argument",
    "check_threads",
    "cores",
    "limit_threads",
    "limit_worker_threads",
    "positive_int",
    "worker_count",
]

HELP = (
    "BLAS threads (default 1: on 2 shared cores threaded BLAS made the sparse solves 5-50x slower)"
)
VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
#: Worker processes a run on this machine takes per core: more only share the cores,
#: each with its own memory (a Table 1 row holds 3-4 GB at level 2).
WORKERS_PER_CORE = 2


def cores():
    """Return the number of cores this process may run on (its CPU affinity where known)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def check_threads(threads):
    """Return ``threads`` if it is an integer >= 1, else raise ValueError."""
    if isinstance(threads, bool) or not isinstance(threads, int) or threads < 1:
        raise ValueError(f"the number of BLAS threads must be an integer >= 1, got {threads!r}")
    return threads


def positive_int(option, most=None, why=None):
    """Return an argparse ``type`` for ``option`` that takes an integer >= 1.

    Parameters
    ----------
    option : str
        The option named in the error message, e.g. ``"--workers"``.
    most : int, optional
        The largest value taken (no bound if None).
    why : str, optional
        The reason for ``most``, in the error message.
    """

    def parse(text):
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise argparse.ArgumentTypeError(f"{option} takes an integer >= 1, got {text!r}")
        if most is not None and value > most:
            raise argparse.ArgumentTypeError(
                f"{option} takes at most {most} ({why}), got {text!r}"
            )
        return value

    return parse


def worker_count(option):
    """Return an argparse ``type`` for ``option``, a number of processes on this machine.

    It takes 1 to `WORKERS_PER_CORE` times `cores`.
    """
    n = cores()
    why = f"{WORKERS_PER_CORE} per core of this machine's {n}; more only share the cores"
    return positive_int(option, WORKERS_PER_CORE * n, why)


def add_threads_argument(parser, *, local=True):
    """Add ``--threads N`` (default 1) to an `argparse.ArgumentParser`.

    Parameters
    ----------
    parser : argparse.ArgumentParser
    local : bool, optional
        The threads run on this machine: N is at most its `cores`.  False leaves the
        bound to the caller, for runs on other machines.
    """
    most = cores() if local else None
    parser.add_argument(
        "--threads",
        type=positive_int("--threads", most, "the cores of this machine"),
        default=1,
        metavar="N",
        help=HELP,
    )


@contextlib.contextmanager
def limit_threads(threads):
    """Run the block with ``threads`` BLAS threads; restore the previous settings after.

    Parameters
    ----------
    threads : int
        At least 1.

    Raises
    ------
    ValueError
        If ``threads`` is not an integer >= 1.
    """
    threads = check_threads(threads)
    before = {name: os.environ.get(name) for name in VARIABLES}
    os.environ.update(dict.fromkeys(VARIABLES, str(threads)))
    try:
        with threadpool_limits(threads, user_api="blas"):
            yield
    finally:
        for name, value in before.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def limit_worker_threads(threads):
    """Pool initializer: ``threads`` BLAS threads for the rest of the worker process."""
    os.environ.update(dict.fromkeys(VARIABLES, str(check_threads(threads))))
    threadpool_limits(threads, user_api="blas")  # not undone: the worker is ours
