"""Benchmark scripts: ``python -m benchmarks.NAME --help``.

Importing the package changes no thread setting; each script's ``main`` limits BLAS to
``--threads`` threads (default 1) for its run, see :mod:`benchmarks._threads`.
"""
