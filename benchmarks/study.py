r"""Parameter studies: independent tasks through any concurrent.futures Executor.

A task is one point of a study, a frozen :class:`Task` (kind, mesh level, Picard
iterate ``l``, Reynolds number ``Re``).  :func:`run_study` submits every task that the
result table does not hold yet to an Executor (``None``: serially, in this process),
collects the rows as they complete (one log line each) and appends them to a JSON table
with a CSV copy next to it; a rerun extends the table.  A task that raises is recorded
with its error message and retried on the next run; the other tasks go on.

Kinds:

- ``"steady"`` (cheap, about a second at level 0): the model for ``Re``, its Stokes
  solution, Picard iterates and Newton steady state, computed afresh (the steady-state
  disk cache is bypassed so ``seconds`` is the cost of the solve); the row has
  ``rel_err = ||v_inf - v_l||_E / ||v_inf||_E``, the final Newton residual and steps,
  ``n_v``, ``n_p`` and ``seconds``.
- ``"table1"`` (expensive, minutes per row at level 0): one row of Table 1 by
  :func:`benchmarks.table1.table1_row` with the options of ``python -m
  benchmarks.table1``; it reads and writes the same disk cache (rows and Riccati pairs
  under ``$WAKECONTROL_CACHE/table1``), so a row computed by either is reused.

``Re = U_max D / nu`` with the inflow peak ``U_max = 1`` and the cylinder diameter
``D = 0.1``: the paper's convention, ``FlowParameters.from_reynolds(Re,
reference='peak')``, so Re = 100 is the default model (``nu = 1e-3``).  The DFG
benchmarks use the mean inflow ``2/3 U_max`` instead (their Re 100 is our Re 150).

Every task runs with the BLAS threads of the study (``--threads``, default 1; the task
sets them itself, so they hold on any executor) and with
``WAKECONTROL_CACHE`` set to the cache directory of the submitting process, so workers
share meshes and cached results (on several machines that directory must be on a shared
file system, or each node keeps its own cache).  Task functions are top-level and their
arguments and results are plain picklable data, as separate worker processes need.

Engines, same code::

    # serially, in this process
    python -m benchmarks.study --level 0 1 --ells 3 5 --re 80 100 --kind steady \
        --out results/study.json
    # this machine, N processes: concurrent.futures.ProcessPoolExecutor (spawn)
    python -m benchmarks.study ... --workers 2
    # this machine, a dask.distributed LocalCluster of N single-thread worker processes
    python -m benchmarks.study ... --dask-local 2
    # several machines: pip install -e "REPO[cluster]" on every node (it installs
    # lowrank, fem and benchmarks, which the scheduler and the workers import), a dask
    # scheduler and workers, then the scheduler's address
    dask scheduler                                      # head node, port 8786
    dask worker tcp://HEAD:8786 --nworkers 2 --nthreads 1  # each node
    python -m benchmarks.study ... --scheduler tcp://HEAD:8786

(``dask-scheduler`` / ``dask-worker`` are the older spellings of the two commands.)
Tested on this machine with a scheduler and a worker process started by hand.
One study run per table at a time: two runs writing the same table would lose rows.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import contextlib
import csv
import itertools
import json
import logging
import math
import multiprocessing
import os
import socket
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path

import fem
from benchmarks._flow import add_level_argument
from benchmarks._threads import (
    add_threads_argument,
    check_threads,
    cores,
    limit_threads,
    worker_count,
)

logger = logging.getLogger("benchmarks.study")

KINDS = ("steady", "table1")
#: Row entries that describe how and when a row was computed rather than its result.
META = ("key", "status", "error", "seconds", "worker", "cache", "finished")


@dataclass(frozen=True, order=True)
class Task:
    """One point of a parameter study.

    Parameters
    ----------
    kind : {'steady', 'table1'}
    level : int
        Mesh level (:data:`fem.LEVELS`).
    l : int
        Picard iterate (0 is the Stokes solution).
    Re : float
        Reynolds number by the inflow peak, ``U_max D / nu`` (module docstring).
    """

    kind: str
    level: int
    l: int
    Re: float

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"task kind must be one of {KINDS}, got {self.kind!r}")
        for name in ("level", "l"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{name} must be a non-negative integer, got {value!r}")
        if self.level not in fem.LEVELS:
            raise ValueError(f"unknown mesh level {self.level}: choose one of {fem.LEVELS}")
        Re = self.Re
        if (
            isinstance(Re, bool)
            or not isinstance(Re, int | float)
            or not (math.isfinite(Re) and Re > 0)
        ):
            raise ValueError(f"Re must be a positive finite number, got {Re!r}")
        object.__setattr__(self, "Re", float(Re))  # Re = 100 and 100.0 are one task

    @property
    def key(self):
        """The task's row key in the table, e.g. ``'steady/level=0/l=3/Re=100'``."""
        return f"{self.kind}/level={self.level}/l={self.l}/Re={self.Re:g}"


@dataclass(frozen=True)
class StudyResult:
    """Outcome of :func:`run_study`.

    Attributes
    ----------
    rows : list of dict
        The whole table after the run (earlier rows first), one dict per task.
    computed : list of str
        Keys of the tasks run now, in the order they finished.
    failed : list of str
        Keys of the tasks run now that raised (their rows have ``status = 'failed'``).
    skipped : list of str
        Keys of the requested tasks already in the table.
    seconds : float
        Wall time of the run.
    """

    rows: list
    computed: list
    failed: list
    skipped: list
    seconds: float
    table: Path = field(default=None)


def _steady(task):
    params = fem.FlowParameters.from_reynolds(task.Re, reference="peak")
    model = fem.cylinder_wake(task.level, params)
    states = fem.steady_states(model, picard_steps=max(10, task.l), cache=False)
    return {
        "n_v": int(model.n_v),
        "n_p": int(model.n_p),
        "nu": params.nu,
        "rel_err": float(states.rel_err[task.l]),
        "newton_residual": float(states.newton_residuals[-1]),
        "newton_steps": len(states.newton_updates),
    }


def _table1(task):
    from benchmarks import table1  # imports lowrank, which the steady kind does not need

    params = fem.FlowParameters.from_reynolds(task.Re, reference="peak")
    model = fem.cylinder_wake(task.level, params)
    row = table1.cached_row(model, task.l)  # the rows of python -m benchmarks.table1
    row = {k: v for k, v in row.items() if k != "l"}
    return {"n_v": int(model.n_v), "n_p": int(model.n_p), "nu": params.nu, **row}


_KINDS = {"steady": _steady, "table1": _table1}


@contextlib.contextmanager
def _cache_environment(cache):
    """Set ``WAKECONTROL_CACHE`` to ``cache`` (if not None) inside the block."""
    old = os.environ.get("WAKECONTROL_CACHE")
    if cache is not None:
        os.environ["WAKECONTROL_CACHE"] = str(cache)
    try:
        yield
    finally:
        if cache is not None and old is None:
            del os.environ["WAKECONTROL_CACHE"]
        elif cache is not None:
            os.environ["WAKECONTROL_CACHE"] = old


def run_task(task, cache=None, threads=1):
    """Run one task and return its table row; never raises for an error of the task.

    Parameters
    ----------
    task : Task
    cache : str, optional
        ``WAKECONTROL_CACHE`` for the duration of the task (unchanged if None).
    threads : int, optional
        BLAS threads for the duration of the task (`benchmarks._threads.limit_threads`).

    Returns
    -------
    dict
        The task's parameters, ``status`` ('ok' or 'failed'), the kind's results or
        ``error`` (the exception's type and message), ``seconds``, ``worker``
        (host:pid), ``cache`` (the cache directory it used) and ``finished`` (Unix
        time).
    """
    with _cache_environment(cache):
        start = time.perf_counter()
        try:
            with limit_threads(threads):
                result = {"status": "ok", **_KINDS[task.kind](task)}
        except Exception as error:  # recorded in the table; the study goes on
            logger.debug("task %s failed:\n%s", task.key, traceback.format_exc())
            result = {"status": "failed", "error": f"{type(error).__name__}: {error}"}
        seconds = time.perf_counter() - start
        used = str(fem.cache_dir())
    return {
        "key": task.key,
        **asdict(task),
        **result,
        "seconds": seconds,
        "worker": f"{socket.gethostname()}:{os.getpid()}",
        "cache": used,
        "finished": time.time(),
    }


def read_table(path):
    """Return the rows of the JSON table at ``path`` (an empty list if it does not exist).

    Raises
    ------
    ValueError
        If the file is not a study table, or not valid JSON (a truncated file).
    """
    path = Path(path)
    if not path.exists():
        return []
    try:
        data = json.loads(path.read_text())
    except ValueError as error:  # also a file that is not UTF-8 text
        raise ValueError(
            f"{path} is not valid JSON (truncated?): {error}; delete it to start the table "
            "afresh (its tasks run again), or choose another table (--out)"
        ) from None
    if not isinstance(data, dict) or not isinstance(data.get("rows"), list):
        raise ValueError(f"{path} is not a study table (a JSON object with a 'rows' list)")
    return data["rows"]


def _flat(row, prefix=""):
    out = {}
    for name, value in row.items():
        if isinstance(value, dict):
            out.update(_flat(value, f"{prefix}{name}."))
        else:
            out[prefix + name] = json.dumps(value) if isinstance(value, list) else value
    return out


def write_table(rows, path):
    """Write ``rows`` to the JSON table ``path`` and its CSV copy (atomically each)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps({"rows": rows}, indent=1))
    tmp.replace(path)
    flat = [_flat(row) for row in rows]
    first = ["key", "kind", "level", "l", "Re", "status"]
    last = [name for name in META if name not in first]
    middle = sorted({c for row in flat for c in row} - set(first) - set(last))
    columns = first + middle + last
    csv_path = path.with_suffix(".csv")
    tmp = csv_path.with_suffix(".csv.tmp")
    with tmp.open("w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=columns)
        writer.writeheader()
        writer.writerows(flat)
    tmp.replace(csv_path)


def _outcomes(pending, executor, cache, threads):
    """Yield ``(task, row)`` as the tasks finish."""
    if executor is None:
        for task in pending:
            yield task, run_task(task, cache, threads)
        return
    futures = {executor.submit(run_task, task, cache, threads): task for task in pending}
    for future in cf.as_completed(futures):
        task = futures[future]
        try:
            row = future.result()
        except Exception as error:  # the worker died or the result did not come back
            row = {
                "key": task.key,
                **asdict(task),
                "status": "failed",
                "error": f"{type(error).__name__}: {error}",
                "finished": time.time(),
            }
        yield task, row


def run_study(tasks, *, executor=None, table=Path("results/study.json"), cache=None, threads=1):
    """Run the tasks of a parameter study that ``table`` does not hold yet.

    Parameters
    ----------
    tasks : iterable of Task
        Duplicates are run once.
    executor : concurrent.futures.Executor, optional
        Where the tasks run, e.g. ``ProcessPoolExecutor(2)`` or a dask
        ``Client(address).get_executor()``; None runs them serially in this process.
        It is not shut down here.
    table : path, optional
        JSON table (a CSV copy is written next to it).  Rows with ``status = 'ok'`` are
        kept and their tasks skipped; failed rows are replaced by the new attempt.
        Written after every finished task, so an interrupted study loses nothing done.
    cache : str or path, optional
        Cache directory for the workers; defaults to this process's
        ``$WAKECONTROL_CACHE`` (if set).
    threads : int, optional
        BLAS threads of every task, wherever it runs.

    Returns
    -------
    StudyResult
    """
    threads = check_threads(threads)
    tasks = list(dict.fromkeys(tasks))
    for task in tasks:
        if not isinstance(task, Task):
            raise ValueError(f"tasks must be Task records, got {type(task).__name__}")
    if cache is None:
        cache = os.environ.get("WAKECONTROL_CACHE")
    cache = None if cache is None else str(cache)
    start = time.perf_counter()
    rows = {row["key"]: row for row in read_table(table)}
    done = {key for key, row in rows.items() if row.get("status") == "ok"}
    pending = [task for task in tasks if task.key not in done]
    skipped = [task.key for task in tasks if task.key in done]
    logger.info(
        "study: %d tasks, %d in %s already, %d to run on %s",
        len(tasks),
        len(skipped),
        table,
        len(pending),
        "this process" if executor is None else type(executor).__name__,
    )
    computed, failed = [], []
    for count, (task, row) in enumerate(_outcomes(pending, executor, cache, threads), start=1):
        rows.pop(task.key, None)  # a retried failure moves to the end
        rows[task.key] = row
        write_table(list(rows.values()), table)
        computed.append(task.key)
        if row["status"] == "ok":
            logger.info(
                "[%d/%d] %s: %s in %.2f s on %s",
                count,
                len(pending),
                task.key,
                _summary(row),
                row["seconds"],
                row["worker"],
            )
        else:
            failed.append(task.key)
            logger.info("[%d/%d] %s: FAILED %s", count, len(pending), task.key, row["error"])
    if not pending:
        write_table(list(rows.values()), table)
    return StudyResult(
        rows=list(rows.values()),
        computed=computed,
        failed=failed,
        skipped=skipped,
        seconds=time.perf_counter() - start,
        table=Path(table),
    )


def _summary(row):
    if row["kind"] == "steady":
        return f"rel_err {row['rel_err']:.4f}, Newton residual {row['newton_residual']:.1e}"
    return f"rel_err {row['rel_err']:.4f}, 1/gamma {row['gamma_inv']:.3f}"


def tasks_grid(kind, levels, ells, reynolds):
    """Return the tasks of the grid ``levels x ells x reynolds`` (every combination)."""
    return [Task(kind, lv, l, Re) for lv, l, Re in itertools.product(levels, ells, reynolds)]


def main(argv=None):
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="See the module docstring for running on a dask cluster.",
    )
    add_level_argument(parser, several=True, default=[0])
    parser.add_argument(
        "--ells", type=int, nargs="+", default=[3, 5], metavar="l", help="Picard iterates l"
    )
    parser.add_argument(
        "--re",
        type=float,
        nargs="+",
        default=[100.0],
        help="Reynolds numbers U_max D / nu by the inflow peak",
    )
    parser.add_argument(
        "--kind",
        choices=KINDS,
        default="steady",
        help="steady: rel_err of v_l; table1: a Table 1 row",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("results/study.json"),
        dest="table",
        metavar="FILE",
        help="JSON table, extended (a .csv beside it)",
    )
    engine = parser.add_mutually_exclusive_group()
    engine.add_argument(
        "--workers",
        type=worker_count("--workers"),
        metavar="N",
        help="ProcessPoolExecutor with N processes",
    )
    engine.add_argument(
        "--dask-local",
        type=worker_count("--dask-local"),
        metavar="N",
        help="dask LocalCluster of N",
    )
    engine.add_argument("--scheduler", help="dask scheduler address, e.g. tcp://host:8786")
    add_threads_argument(parser, local=False)  # a --scheduler's workers run elsewhere
    args = parser.parse_args(argv)
    if args.scheduler is None and args.threads > cores():
        parser.error(
            f"--threads takes at most {cores()} (the cores of this machine, where the tasks "
            f"run without --scheduler), got {args.threads}"
        )
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(message)s", datefmt="%H:%M:%S")
    for name in ("skfem", "lowrank", "fem", "benchmarks.table1"):
        logging.getLogger(name).setLevel(logging.WARNING)
    try:
        tasks = tasks_grid(args.kind, args.levels, args.ells, args.re)
        read_table(args.table)  # a table that cannot be extended stops the run before work
    except ValueError as error:
        parser.error(str(error))

    if args.workers is not None:
        context = multiprocessing.get_context("spawn")  # fresh interpreters, as dask's
        with cf.ProcessPoolExecutor(args.workers, mp_context=context) as executor:
            result = run_study(tasks, executor=executor, table=args.table, threads=args.threads)
    elif args.dask_local is not None or args.scheduler is not None:
        from distributed import Client, LocalCluster

        logging.getLogger("distributed").setLevel(logging.WARNING)  # its import sets INFO
        if args.scheduler is not None:
            client = Client(args.scheduler)
        else:
            cluster = LocalCluster(
                n_workers=args.dask_local,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",  # any free port: 8787 may be taken
            )
            client = Client(cluster)
        try:
            logger.info("dask: %s", client)
            result = run_study(
                tasks,
                executor=client.get_executor(pure=False),
                table=args.table,
                threads=args.threads,
            )
        finally:
            client.close()
            if args.scheduler is None:
                cluster.close()
    else:
        result = run_study(tasks, table=args.table, threads=args.threads)

    print(
        f"{len(result.computed)} tasks run ({len(result.failed)} failed), "
        f"{len(result.skipped)} already in the table; {result.seconds:.1f} s wall"
    )
    print(f"wrote {args.table} and {args.table.with_suffix('.csv')} ({len(result.rows)} rows)")
    return result


if __name__ == "__main__":
    # Run main of the module imported by name, so tasks pickle as references to
    # benchmarks.study.run_task (importable on the workers), not by value from __main__.
    from benchmarks.study import main as _main

    _main()
