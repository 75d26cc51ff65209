"""Our Riccati solvers side by side with PyM.E.S.S. and pyMOR on the same matrices.

``python -m benchmarks.peers --out results/peers.json`` solves, in one run and to one
tolerance, the LQG control Riccati equation

    A^T X E + E^T X A - E^T X B B^T X E + C^T C = 0   (projected on ker J for index 2)

on

- ``external``: the FEniCS cylinder wake at Re = 100 (benchmarks.external, index-2,
  unstable, 5812 velocities, m = 6, p = 8) with our RADI and Newton-ADI, pyMOR's RADI
  on the saddle-point matrices as for ``mac`` and PyM.E.S.S.'s
  ``EquationGRiccatiDAE2`` + ``lrnm`` (delta = -0.02; it needs a stabilizing initial
  feedback, which it gets from a loose RADI run of ours, timed separately);
- ``fdm``: a 2D convection-diffusion operator (central finite differences on the unit
  square, Dirichlet, n = n0^2, m = p = 2, stable) with our RADI and Newton-ADI,
  pyMOR's ``RADIRiccatiSolver`` and PyM.E.S.S.'s ``EquationGRiccati`` + ``lrnm``;
- ``mac``: the MAC Stokes pencil (`lowrank.gallery.mac_stokes`, index 2, stable, m = p
  = 5) with our RADI on `lowrank.SaddlePointPencil`, PyM.E.S.S.'s
  ``EquationGRiccatiDAE2`` + ``lrnm`` and pyMOR's RADI on the unreduced saddle-point
  matrices ``([[A, J^T], [J, 0]], diag(E, 0))`` with ``C^T`` projected on ``ker J``
  beforehand (pyMOR has no index-2 equations; its shifted solves of the bordered matrix
  keep the velocities in ``ker J``, and only the constant term needs the projection);
- ``chain``: the triple chain oscillator (`lowrank.gallery.triple_chain`, Saak's
  damping alpha = beta = 0.01 with three dampers, one input, the all-ones position
  output) with our RADI on `lowrank.SecondOrderPencil`, pyMOR's RADI on the first-order
  form of its ``SecondOrderModel.to_lti()`` and PyM.E.S.S.'s ``EquationGRiccatiSO2``
  (the same first-order form) + ``lrnm``;
- ``index1``: the power network (`lowrank.gallery.power_network`, semi-explicit index
  1) with our RADI on `lowrank.Index1Pencil`, PyM.E.S.S.'s ``EquationGRiccatiDAE1`` +
  ``lrnm`` and pyMOR's RADI on the unreduced block matrices ``([[A11, A12], [A21,
  A22]], diag(E11, 0))`` (the Kron-reduced ODE ``A11 - A12 A22^{-1} A21`` is dense);
- ``bt``: balanced truncation of ``fdm``, ``mac`` and ``chain`` to one order: our
  `lowrank.balanced_truncation` against pyMOR's ``BTReductor`` (square-root method,
  Gramians by its ADI to the same tolerance; on ``mac`` the saddle-point matrices with
  ``B`` and ``C^T`` projected, on ``chain`` its ``SecondOrderModel.to_lti()``, both
  allowed `BT_CHAIN_MAXITER` ADI steps), with both a-priori bounds and both errors
  ``||G - G_r||_Hinf`` from the same `lowrank.hinf.hinf_norm` call.

Every factor's residual is computed the same way (``lowrank.riccati_residual``, relative
Frobenius norm of the projected residual, from the factor only).  Each peer's own
stopping test differs (pyMOR and PyM.E.S.S. test relative 2-norms), so the table shows
the residual actually reached and the ratios of times and residuals.

PyM.E.S.S. 1.0 only installs on CPython <= 3.10 with numpy 1.26 and scipy < 1.12: it runs
in its own venv (``python -m benchmarks.peers --setup`` creates it under
``$WAKECONTROL_CACHE/venvs/pymess``) as a subprocess, and the matrices go through .npz
files; it runs only with ``--pymess``, which names the interpreter it runs.  pyMOR 2026.1
does not conflict with our numpy/scipy and is imported in-process (``--setup``
pip-installs it if missing).  A peer that is not installed or not requested is reported
and skipped.  Every solver runs with ``--threads`` BLAS threads
(default 1), the PyM.E.S.S. subprocess through the environment variables it inherits.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import logging
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from benchmarks._flow import add_flow_arguments, flow_parameters
from benchmarks._threads import add_threads_argument, limit_threads
from lowrank.gallery import fdm_convection_diffusion, mac_stokes, power_network, triple_chain

RUNNER = Path(__file__).resolve().parent / "_peers" / "pymess_runner.py"
PYMESS_REQUIREMENTS = ["pymess==1.0.*", "numpy==1.26.*", "scipy<1.12"]
PYMOR_REQUIREMENT = "pymor==2026.1.*"
#: Factorizations our pencils keep, as in the other benchmarks: RADI and the adaptive
#: shifts of Newton-ADI use each shift once, and PARDISO's first factorization in each
#: cache slot does a full symbolic analysis (2.7x a refactorization on the fdm problem).
CACHE_SIZE = 2
#: RADI steps allowed to every solver on the triple chain (its lightest modes decay as
#: exp(-0.012 t): several hundred steps, more than our default 300) and the power network.
MAXITER = 1000
#: LR-ADI steps allowed to both balanced truncations: the default of lradi and of pyMOR's
#: ADILyapunovSolver, and on the triple chain (one input and one output: a column per
#: real step; 1,203 and 1,441 steps at 1,000 masses a chain) more.
BT_MAXITER, BT_CHAIN_MAXITER = 500, 3000
#: Relative tolerance of the H-inf norms of the balanced truncation errors (1e-8 did not
#: converge in 50 iterations on the fdm error system at n = 90,000: a gap of 3e-8).
HINF_RTOL = 1e-6


def cache_dir():
    """Return ``$WAKECONTROL_CACHE`` (default ``~/.cache/wakecontrol``)."""
    return Path(os.environ.get("WAKECONTROL_CACHE") or Path.home() / ".cache" / "wakecontrol")


def pymess_location():
    """Return where the python of the pymess venv is looked for.

    ``$WAKECONTROL_PYMESS_PYTHON`` overrides the default
    ``$WAKECONTROL_CACHE/venvs/pymess/bin/python``.
    """
    return os.environ.get("WAKECONTROL_PYMESS_PYTHON") or str(
        cache_dir() / "venvs" / "pymess" / "bin" / "python"
    )


def pymess_python():
    """Return the python at `pymess_location` if pymess imports there, else None.

    That python is run (``import pymess``), and a line says so.
    """
    python = pymess_location()
    if not Path(python).is_file():
        return None
    print(f"PyM.E.S.S.: running {python} -c 'import pymess'", flush=True)
    probe = subprocess.run([python, "-c", "import pymess"], capture_output=True, text=True)
    return python if probe.returncode == 0 else None


def have_pymor():
    """Return True if pyMOR with ``RADIRiccatiSolver`` is importable here."""
    if importlib.util.find_spec("pymor") is None:
        return False
    try:
        from pymor.solvers.matrix_equations.radi import RADIRiccatiSolver  # noqa: F401
    except ImportError:
        return False
    return True


def _python310():
    """Return a CPython 3.10 that runs: pyenv's newest 3.10, else a python3.10 on PATH.

    A pyenv shim on PATH exists whether or not 3.10 is among pyenv's selected versions
    (it then exits with 127), so every candidate is run before it is chosen.
    """
    candidates = sorted(Path.home().glob(".pyenv/versions/3.10*/bin/python"), reverse=True)
    for directory in os.environ.get("PATH", "").split(os.pathsep):
        if (Path(directory) / "python3.10").is_file():
            candidates.append(Path(directory) / "python3.10")
    for candidate in candidates:
        probe = subprocess.run([str(candidate), "-c", "import sys"], capture_output=True)
        if probe.returncode == 0:
            return str(candidate)
    return None


def setup():
    """Create the pymess venv (CPython 3.10) and install pyMOR here if missing."""
    venv = cache_dir() / "venvs" / "pymess"
    if pymess_python() is None:
        base = _python310()
        if base is None:
            print("no CPython 3.10 found (pyenv install 3.10 first): pymess not installed")
        else:
            print(f"creating {venv} with {base}")
            subprocess.run([base, "-m", "venv", str(venv)], check=True)
            subprocess.run(
                [str(venv / "bin" / "pip"), "install", "-q", *PYMESS_REQUIREMENTS], check=True
            )
    print(f"pymess: {pymess_python() or 'NOT available'}")
    if not have_pymor():
        print(f"installing {PYMOR_REQUIREMENT} into {sys.executable}")
        subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", PYMOR_REQUIREMENT], check=True
        )
    print(f"pyMOR: {'available' if have_pymor() else 'NOT available'}")


def _residual(pencil, Z, B, C):
    from lowrank import riccati_residual

    if Z.shape[1] == 0:
        return float("nan")
    return riccati_residual(pencil, Z, B, C, trans=True)


def run_ours(pencil, B, C, *, tol, method, label=None, **options):
    """Solve the control equation with our ``radi`` or ``newton_adi``; return a row.

    ``label`` is appended to the solver's name (``"wakecontrol radi, tol 1e-12"``);
    ``options`` go to the solver (``maxiter``).
    """
    from lowrank import newton_adi, radi

    solver = {"radi": radi, "newton_adi": newton_adi}[method]
    start, cpu = time.perf_counter(), time.process_time()
    factorizations = pencil.factorizations
    result = solver(pencil, B, C, trans=True, tol=tol, **options)
    seconds = time.perf_counter() - start
    return {
        "solver": f"wakecontrol {method}" + (f", {label}" if label else ""),
        "tol": tol,
        "seconds": seconds,
        "cpu_seconds": time.process_time() - cpu,
        "rank": int(result.Z.shape[1]),
        "iterations": int(result.iterations),
        "factorizations": int(pencil.factorizations - factorizations),
        "rel_residual": _residual(pencil, result.Z, B, C),
        "own_residual": float(result.rel_residual),
        "Z": result.Z,
        "K": result.K,
    }


def quiet_pymor():
    """Set pyMOR's loggers to warnings (its reductors log every stage)."""
    from pymor.core.logger import set_log_levels

    set_log_levels({"pymor": "WARN"})


def pymor_equation(A, E, B, C):
    """Return pyMOR's control ``RiccatiEquation`` of sparse ``A``, ``E`` (None: I), B, C."""
    from pymor.solvers.matrix_equations.equations import RiccatiEquation

    return RiccatiEquation.from_matrices(A, E, B, C, trans=True)


def run_pymor_radi(equation, n, *, tol, label=None, maxiter=500):
    """Run pyMOR's RADIRiccatiSolver on a pyMOR ``RiccatiEquation``; return a row.

    The row's factor is the first ``n`` rows of pyMOR's (those of the velocities or the
    differential states of an unreduced DAE); ``label`` is appended to the solver's name;
    ``maxiter`` is pyMOR's ``radi_maxiter`` (its default 500).
    """
    from pymor.solvers.matrix_equations.radi import RADIRiccatiSolver

    quiet_pymor()
    solver = RADIRiccatiSolver(radi_tol=tol, radi_maxiter=maxiter)
    start, cpu = time.perf_counter(), time.process_time()
    Z = equation.solve_lr(solver=solver).to_numpy()
    seconds = time.perf_counter() - start
    cpu = time.process_time() - cpu
    Z = Z if Z.shape[0] == equation.dim else Z.T
    return {
        "solver": "pyMOR 2026.1 RADIRiccatiSolver" + (f" ({label})" if label else ""),
        "seconds": seconds,
        "cpu_seconds": cpu,
        "rank": int(Z.shape[1]),
        "Z": np.ascontiguousarray(Z[:n]),
    }


def run_pymor_saddle(pencil, E, A, J, B, C, *, tol):
    """Run pyMOR's RADI on the unreduced saddle-point matrices, ``C^T`` projected; return a row.

    pyMOR has no index-2 equations; its shifted solves with ``[[A + s E, J^T], [J, 0]]``
    keep the velocities in ``ker J``, and only the constant term needs the projection
    (``Pi^T C^T``, as our RADI projects it, one solve with ``pencil``, added to the row's
    CPU seconds).  The row's factor is the velocity part.
    """
    cpu = time.process_time()
    projected = pencil.project(C.T)
    projection_cpu = time.process_time() - cpu
    equation = pymor_equation(*_unreduced([[A, J.T], [J, None]], E, B, projected.T))
    row = run_pymor_radi(equation, E.shape[0], tol=tol, label="saddle point, C^T projected")
    row["projection_cpu_seconds"] = projection_cpu
    row["cpu_seconds"] += projection_cpu
    return row


def _unreduced(blocks, E11, B, C):
    """Return ``A = [[A11, A12], [A21, A22]]``, ``diag(E11, 0)``, ``[B; 0]``, ``[C, 0]``.

    The DAE with its algebraic (or pressure) unknowns kept, for peers without DAE
    equations; ``blocks`` is ``[[A11, A12], [A21, A22]]`` (sparse or None).
    """
    A = sp.bmat(blocks, format="csr")
    n1 = E11.shape[0]
    n2 = A.shape[0] - n1
    E = sp.block_diag([E11, sp.csr_matrix((n2, n2))], format="csr")
    B = np.vstack([B, np.zeros((n2, B.shape[1]))])
    C = np.hstack([C, np.zeros((C.shape[0], n2))])
    return A, E, B, C


def _put_sparse(arrays, name, M):
    M = sp.csr_matrix(M)
    arrays[f"{name}_data"], arrays[f"{name}_indices"] = M.data, M.indices
    arrays[f"{name}_indptr"], arrays[f"{name}_shape"] = M.indptr, np.array(M.shape)


#: The name of each kind of PyM.E.S.S. equation in the rows (``benchmarks/_peers``).
PYMESS_EQUATIONS = {"std": "", "dae2": "DAE2", "dae1": "DAE1", "so2": "SO2"}


def run_pymess(python, kind, matrices, B, C, *, tol, K0=None, delta=-0.02, timeout=None):
    """PyM.E.S.S. lrnm in its venv (subprocess, BLAS threads as in the environment); return a row.

    ``kind`` and the sparse ``matrices`` (a dict by name) are those of
    ``benchmarks/_peers/pymess_runner.py``.  A run that takes longer than ``timeout``
    seconds is stopped and gives a failed row (on the external model lrnm does not
    converge, see docs/peers.md).
    """
    if kind not in PYMESS_EQUATIONS:
        raise ValueError(f"kind must be one of {sorted(PYMESS_EQUATIONS)}, got {kind!r}")
    arrays = {"kind": kind, "B": B, "C": C, "trans": 1, "tol": tol, "delta": delta}
    for name, M in matrices.items():
        _put_sparse(arrays, name, M)
    if K0 is not None:
        arrays["K0"] = K0
    equation = PYMESS_EQUATIONS[kind] + (f", delta {delta:g}" if kind == "dae2" else "")
    name = "PyM.E.S.S. 1.0 lrnm" + (f" ({equation})" if equation else "")
    with tempfile.TemporaryDirectory() as tmp:
        inp, out = Path(tmp) / "in.npz", Path(tmp) / "out.npz"
        np.savez(inp, **arrays)
        start, children = time.perf_counter(), resource.getrusage(resource.RUSAGE_CHILDREN)
        try:
            proc = subprocess.run(
                [python, str(RUNNER), str(inp), str(out)],
                capture_output=True,
                text=True,
                timeout=timeout,
            )
        except subprocess.TimeoutExpired:
            return {
                "solver": name,
                "ok": False,
                "status": f"stopped after {timeout:.0f} s",
                "message": f"lrnm did not finish within {timeout:.0f} s (--peer-timeout)",
                "Z": np.zeros((B.shape[0], 0)),
            }
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        process_cpu = (after.ru_utime + after.ru_stime) - (children.ru_utime + children.ru_stime)
        if proc.returncode != 0 or not out.is_file():
            return {
                "solver": name,
                "ok": False,
                "message": (proc.stderr or proc.stdout)[-2000:],
                "Z": np.zeros((B.shape[0], 0)),
            }
        with np.load(out) as z:
            row = {k: z[k].item() if z[k].ndim == 0 else z[k] for k in z.files}
    row["solver"] = name
    # by lrnm's own test (relative 2-norm residual), which it may stop short of
    row["converged"] = bool(row["ok"] and row.get("res2", np.inf) <= tol)
    row["subprocess_seconds"] = wall
    row["subprocess_cpu_seconds"] = process_cpu
    row["rank"] = int(row["Z"].shape[1])
    return row


NOT_INSTALLED = "not installed (python -m benchmarks.peers --setup)"
NOT_REQUESTED = "not requested (--pymess runs it)"
#: The peers' 2-norm stopping tests end below the tolerance in our Frobenius residual
#: (pyMOR's RADI at 6e-13 for 1e-10 on fdm at n = 10,000), so RADI also runs to
#: tol / TIGHTER, for a comparison at equal or smaller residual.
TIGHTER = 100


def run_ours_rows(problem, make_pencil, B, C, *, tol, methods=("radi",), **options):
    """Our rows of a problem: each method to ``tol``, then RADI to ``tol / TIGHTER``.

    ``make_pencil()`` returns a fresh pencil (keeping `CACHE_SIZE` factorizations) per
    solve, so no solve reuses another's factorizations; ``options`` go to every solve.
    """
    rows = []
    for method, method_tol in [(m, tol) for m in methods] + [("radi", tol / TIGHTER)]:
        label = None if method_tol == tol else f"tol {method_tol:.0e}"
        pencil = make_pencil()
        print(f"{problem}: wakecontrol {method} to {method_tol:.0e} ...", flush=True)
        row = run_ours(pencil, B, C, tol=method_tol, method=method, label=label, **options)
        rows.append(_finish(row, pencil, B, C))
    return rows


def _skip(skipped, problem, peer, reason=NOT_INSTALLED):
    """Print and record that ``peer`` does not run on ``problem``, and why."""
    print(f"{problem}: {peer} {reason}: skipped")
    skipped.append({"peer": peer, "reason": reason})


def _finish(row, pencil, B, C):
    if "rel_residual" not in row:
        row["rel_residual"] = _residual(pencil, row["Z"], B, C)
    row.pop("Z", None)
    row.pop("K", None)
    row = {k: (v.item() if isinstance(v, np.generic) else v) for k, v in row.items()}
    _print_row(row)
    return row


def _accuracy(row):
    """Return the size and accuracy cells of a row: (rank, residual) or (order, bound, error)."""
    if "hinf_error" in row:
        error = ("error " if row["hinf_converged"] else "error >= ") + f"{row['hinf_error']:.2e}"
        return f"order {row['order']}", f"bound {row['bound']:.2e}, {error}"
    stopped = " (not converged by its own test)" if row.get("converged") is False else ""
    return f"rank {row['rank']}", f"rel. residual {row['rel_residual']:.2e}{stopped}"


def _reference(rows):
    """Return the first successful row of ours (the one the ratios divide by), or None."""
    return next(
        (r for r in rows if r.get("ok", True) and r["solver"].startswith("wakecontrol")), None
    )


def _print_row(row, ref=None):
    if not row.get("ok", True):
        print(f"  {row['solver']:<42} FAILED: {row.get('message', '')[:200]}")
        return
    ratio = ""
    if ref is not None and ref is not row:
        ratio = f"  CPU x{row['cpu_seconds'] / ref['cpu_seconds']:.2f}"
        if "rel_residual" in row:
            ratio += f"  residual x{row['rel_residual'] / ref['rel_residual']:.2g}"
    size, accuracy = _accuracy(row)
    print(
        f"  {row['solver']:<44} {row['cpu_seconds']:8.2f} s CPU {row['seconds']:8.2f} s wall"
        f"  {size:>10}  {accuracy}{ratio}"
    )


def bench_external(*, tol, nu, pymess, timeout=None):
    """The index-2 external model: ours against pyMOR's RADI and PyM.E.S.S. DAE2.

    The FEniCS model (`fem.fenics_wake`) at viscosity ``nu``, linearized about its
    steady state.
    """
    from fem import fenics_wake
    from lowrank import SaddlePointPencil, radi

    model = fenics_wake(nu)
    ext = model.linearize(model.steady_states().v_inf)
    rows = run_ours_rows(
        "external",
        lambda: SaddlePointPencil(ext.E, ext.A, ext.J, cache_size=CACHE_SIZE),
        ext.B,
        ext.C,
        tol=tol,
        methods=("radi", "newton_adi"),
    )
    pencil = SaddlePointPencil(ext.E, ext.A, ext.J)
    skipped = []
    if have_pymor():
        # A is unstable; pyMOR's RADI needs no initial feedback
        print("external: pyMOR RADI (saddle-point matrices, C^T projected) ...", flush=True)
        row = run_pymor_saddle(pencil, ext.E, ext.A, ext.J, ext.B, ext.C, tol=tol)
        rows.append(_finish(row, pencil, ext.B, ext.C))
    else:
        _skip(skipped, "external", "pyMOR")
    if pymess is None:
        _skip(skipped, "external", "PyM.E.S.S.", NOT_REQUESTED)
    else:
        # A is unstable: lrnm needs a stabilizing K0; give it the one our Newton-ADI starts
        # from (a RADI run to 1e-4), and time that separately.
        start, cpu = time.perf_counter(), time.process_time()
        init = radi(SaddlePointPencil(ext.E, ext.A, ext.J), ext.B, ext.C, trans=True, tol=1e-4)
        k0_seconds, k0_cpu = time.perf_counter() - start, time.process_time() - cpu
        print("external: PyM.E.S.S. lrnm (DAE2) ...", flush=True)
        row = run_pymess(
            pymess,
            "dae2",
            {"E": ext.E, "A": ext.A, "J": ext.J},
            ext.B,
            ext.C,
            tol=tol,
            K0=np.ascontiguousarray(init.K.T),
            timeout=timeout,
        )
        row["k0_seconds"], row["k0_cpu_seconds"] = k0_seconds, k0_cpu
        if row.get("ok", True):
            row["lrnm_seconds"], row["lrnm_cpu_seconds"] = row["seconds"], row["cpu_seconds"]
            row["seconds"] = row["lrnm_seconds"] + k0_seconds
            row["cpu_seconds"] = row["lrnm_cpu_seconds"] + k0_cpu
        rows.append(_finish(row, pencil, ext.B, ext.C))
    return _record("external", ext.B, ext.C, rows, n_p=int(ext.J.shape[0]), nu=nu, skipped=skipped)


def _record(problem, B, C, rows, **extra):
    """The JSON record of one problem: its sizes, extra fields and the solver rows."""
    return {
        "problem": problem,
        "n": B.shape[0],
        "m": B.shape[1],
        "p": C.shape[0],
        **extra,
        "rows": rows,
    }


def _warm_up():
    """Load the sparse solver libraries and compile the kernels before anything is timed.

    The first factorization in a process loads MKL PARDISO and the first solver call
    compiles numba kernels: about 1 s CPU that would otherwise land on whichever solver
    runs first (ours).
    """
    from lowrank import SparsePencil, newton_adi, radi

    A, B, C = fdm_convection_diffusion(10)
    for solver in (radi, newton_adi):
        solver(SparsePencil(None, A), B, C, trans=True, tol=1e-8)


def bench_fdm(*, tol, n0, pymess, timeout=None):
    """The ODE-type convection-diffusion problem: ours against pyMOR and PyM.E.S.S."""
    from lowrank import SparsePencil

    A, B, C = fdm_convection_diffusion(n0)
    E = sp.identity(A.shape[0], format="csr")
    rows = run_ours_rows(
        "fdm",
        lambda: SparsePencil(None, A, cache_size=CACHE_SIZE),
        B,
        C,
        tol=tol,
        methods=("radi", "newton_adi"),
    )
    pencil = SparsePencil(None, A)
    skipped = []
    if have_pymor():
        print("fdm: pyMOR RADI ...", flush=True)
        row = run_pymor_radi(pymor_equation(A, None, B, C), A.shape[0], tol=tol)
        rows.append(_finish(row, pencil, B, C))
    else:
        _skip(skipped, "fdm", "pyMOR")
    if pymess is None:
        _skip(skipped, "fdm", "PyM.E.S.S.", NOT_REQUESTED)
    else:
        print("fdm: PyM.E.S.S. lrnm ...", flush=True)
        row = run_pymess(pymess, "std", {"A": A, "E": E}, B, C, tol=tol, timeout=timeout)
        rows.append(_finish(row, pencil, B, C))
    return _record("fdm", B, C, rows, n0=n0, skipped=skipped)


def bench_mac(*, tol, cells, pymess, timeout=None):
    """The MAC Stokes pencil (index 2): ours against PyM.E.S.S. DAE2 and pyMOR's RADI.

    pyMOR solves on the unreduced saddle-point matrices with ``C^T`` projected on
    ``ker J`` by our pencil (one solve with ``[[E, J^T], [J, 0]]``, timed with its row).
    """
    from lowrank import SaddlePointPencil

    E, A, J, B, C = mac_stokes(cells)
    rows = run_ours_rows(
        f"mac ({cells} x {cells} cells)",
        lambda: SaddlePointPencil(E, A, J, cache_size=CACHE_SIZE),
        B,
        C,
        tol=tol,
    )
    pencil = SaddlePointPencil(E, A, J)
    skipped = []
    if have_pymor():
        print("mac: pyMOR RADI (saddle-point matrices, C^T projected) ...", flush=True)
        rows.append(_finish(run_pymor_saddle(pencil, E, A, J, B, C, tol=tol), pencil, B, C))
    else:
        _skip(skipped, "mac", "pyMOR")
    if pymess is None:
        _skip(skipped, "mac", "PyM.E.S.S.", NOT_REQUESTED)
    else:
        print("mac: PyM.E.S.S. lrnm (DAE2) ...", flush=True)
        row = run_pymess(pymess, "dae2", {"E": E, "A": A, "J": J}, B, C, tol=tol, timeout=timeout)
        rows.append(_finish(row, pencil, B, C))
    return _record("mac", B, C, rows, cells=cells, n_p=int(J.shape[0]), skipped=skipped)


def bench_chain(*, tol, n, pymess, timeout=None):
    """The triple chain (second order): ours against pyMOR's and PyM.E.S.S.'s first-order forms.

    All three solve the same first-order system ``E = diag(I, M)``,
    ``A = [[0, I], [-K, -D]]``: ours through `lowrank.SecondOrderPencil`, pyMOR through
    the operators of ``SecondOrderModel.to_lti()``, PyM.E.S.S. through
    ``EquationGRiccatiSO2``.
    """
    from lowrank import SecondOrderPencil

    M, D, K, B1, C1 = triple_chain(n)
    pencil = SecondOrderPencil(M, D, K)
    B, C = pencil.first_order(B1, C1)
    rows = run_ours_rows(
        f"chain (n = {n} masses a chain)",
        lambda: SecondOrderPencil(M, D, K, cache_size=CACHE_SIZE),
        B,
        C,
        tol=tol,
        maxiter=MAXITER,
    )
    skipped = []
    if have_pymor():
        from pymor.models.iosys import SecondOrderModel
        from pymor.solvers.matrix_equations.equations import RiccatiEquation

        print("chain: pyMOR RADI (SecondOrderModel.to_lti()) ...", flush=True)
        lti = SecondOrderModel.from_matrices(M, D, K, B1, C1).to_lti()
        equation = RiccatiEquation(
            lti.A, lti.E, lti.B.as_range_array(), lti.C.as_source_array(), trans=True
        )
        row = run_pymor_radi(equation, pencil.n, tol=tol, label="to_lti", maxiter=MAXITER)
        rows.append(_finish(row, pencil, B, C))
    else:
        _skip(skipped, "chain", "pyMOR")
    if pymess is None:
        _skip(skipped, "chain", "PyM.E.S.S.", NOT_REQUESTED)
    else:
        print("chain: PyM.E.S.S. lrnm (SO2) ...", flush=True)
        # the force B1 and the first-order C, the shapes lrnm takes for the control equation
        row = run_pymess(pymess, "so2", {"M": M, "D": D, "K": K}, B1, C, tol=tol, timeout=timeout)
        rows.append(_finish(row, pencil, B, C))
    return _record("chain", B, C, rows, n_x=pencil.n_x, skipped=skipped)


def bench_index1(*, tol, buses, pymess, timeout=None):
    """The power network (index 1): ours against PyM.E.S.S. DAE1 and pyMOR's RADI.

    pyMOR solves on the unreduced block matrices (E singular): its shifted solves with
    ``[[A11 + s E11, A12], [A21, A22]]`` are those of the Schur complement on ``x1``.
    The Kron-reduced ODE itself is not given to pyMOR: ``A12 A22^{-1} A21`` is dense
    (the inverse of the grounded network Laplacian couples every generator to every
    other), ``(2 n_g)^2`` entries from ``n_g`` solves, and every shift would need a
    dense factorization.
    """
    from lowrank import Index1Pencil

    E11, A11, A12, A21, A22, B, C = power_network(buses)
    blocks = (E11, A11, A12, A21, A22)
    rows = run_ours_rows(
        f"index1 ({buses} buses)",
        lambda: Index1Pencil(*blocks, cache_size=CACHE_SIZE),
        B,
        C,
        tol=tol,
        maxiter=MAXITER,
    )
    pencil = Index1Pencil(*blocks)
    skipped = [
        {
            "peer": "pyMOR (Kron-reduced ODE)",
            "reason": "A11 - A12 A22^{-1} A21 is dense: a dense factorization per shift",
        }
    ]
    unreduced = _unreduced([[A11, A12], [A21, A22]], E11, B, C)
    if have_pymor():
        print("index1: pyMOR RADI (unreduced block matrices) ...", flush=True)
        equation = pymor_equation(*unreduced)
        row = run_pymor_radi(equation, pencil.n, tol=tol, label="unreduced DAE", maxiter=MAXITER)
        rows.append(_finish(row, pencil, B, C))
    else:
        _skip(skipped, "index1", "pyMOR")
    if pymess is None:
        _skip(skipped, "index1", "PyM.E.S.S.", NOT_REQUESTED)
    else:
        print("index1: PyM.E.S.S. lrnm (DAE1) ...", flush=True)
        names = ("E11", "A11", "A12", "A21", "A22")
        # B of the differential states, C of all of them: what lrnm takes for this equation
        row = run_pymess(
            pymess,
            "dae1",
            dict(zip(names, blocks, strict=True)),
            B,
            unreduced[3],
            tol=tol,
            timeout=timeout,
        )
        row["Z"] = np.ascontiguousarray(row["Z"][: pencil.n])
        rows.append(_finish(row, pencil, B, C))
    return _record(
        "index1", B, C, rows, buses=buses, n_algebraic=int(A22.shape[0]), skipped=skipped
    )


def _hinf_error(system, A_r, E_r, B_r, C_r):
    """``||G - G_r||_Hinf`` of a reduced model by `lowrank.hinf.hinf_norm` (`HINF_RTOL`).

    Returns the norm and whether hinf_norm converged and certified it (if not, the norm
    is a lower bound, or nan if a term's stability could not be certified).
    """
    from lowrank import SparsePencil, UncertifiedError
    from lowrank.errors import HinfConvergenceError
    from lowrank.hinf import hinf_norm
    from lowrank.transfer import DescriptorSystem

    E_r = None if E_r is None else sp.csr_matrix(E_r)
    reduced = DescriptorSystem(SparsePencil(E_r, sp.csr_matrix(A_r)), B_r, C_r)
    try:
        result = hinf_norm(system - reduced, rtol=HINF_RTOL)
        return float(result.norm), result.converged  # not at the terms' rounding level
    except (HinfConvergenceError, UncertifiedError) as err:
        print(f"  hinf_norm: {err}")
        # a partial norm (a lower bound), or nan where the stability test could not certify
        return float(getattr(err.result, "norm", np.nan)), False


def _bt_rows(name, make_pencil, B, C, *, order, gramian_tol, pymor_model, maxiter):
    """Our balanced truncation and pyMOR's ``BTReductor`` on one model; return the rows.

    Ours runs twice on fresh pencils from ``make_pencil()``: as by default, with the
    global stability test of `lowrank.lradi` before the Gramians, and without it
    (``check_stability=False``), the work pyMOR does (its Gramians assume a stable
    system).  ``pymor_model()`` builds pyMOR's ``LTIModel`` (None: pyMOR is not run).
    Times are those of the reductions (the test, both Gramians, the SVD, the
    projection); the H-inf errors are computed afterwards, by the same code for every
    reduced model.
    """
    from lowrank import DescriptorSystem, UncertifiedError, balanced_truncation

    system = DescriptorSystem(make_pencil(), B, C)
    rows, reduced = [], []
    for check, label in ((True, ""), (False, " (check_stability=False)")):
        print(f"bt {name}: wakecontrol balanced_truncation{label} ...", flush=True)
        start, cpu = time.perf_counter(), time.process_time()
        try:
            ours = balanced_truncation(
                make_pencil(),
                B,
                C,
                order=order,
                gramian_tol=gramian_tol,
                check_stability=check,
                maxiter=maxiter,
            )
        except UncertifiedError as err:  # a row of its own, not the end of the run
            seconds = time.perf_counter() - start
            print(f"  not certified after {seconds:.0f} s: {err}", flush=True)
            rows.append(
                {
                    "solver": "wakecontrol balanced_truncation" + label,
                    "ok": False,
                    "status": f"stability not certified after {seconds:.0f} s",
                    "message": str(err),
                    "seconds": seconds,
                    "cpu_seconds": time.process_time() - cpu,
                }
            )
            reduced.append(None)
            continue
        rows.append(
            {
                "solver": "wakecontrol balanced_truncation" + label,
                "seconds": time.perf_counter() - start,
                "cpu_seconds": time.process_time() - cpu,
                "order": ours.order,
                "bound": ours.bound,
                "gramian_ranks": [
                    ours.controllability.Z.shape[1],
                    ours.observability.Z.shape[1],
                ],
            }
        )
        reduced.append((ours.A, None, ours.B, ours.C))
    model = pymor_model()
    if model is not None:
        from pymor.reductors.bt import BTReductor

        quiet_pymor()
        print(f"bt {name}: pyMOR BTReductor (order {order}, square root) ...", flush=True)
        start, cpu = time.perf_counter(), time.process_time()
        reductor = BTReductor(model)
        A_r, B_r, C_r, _, E_r = reductor.reduce(order, projection="sr").to_matrices()
        row = {
            "solver": "pyMOR 2026.1 BTReductor",
            "seconds": time.perf_counter() - start,
            "cpu_seconds": time.process_time() - cpu,
            "order": order,
            "bound": float(reductor.error_bounds()[order - 1]),
            "gramian_ranks": [len(g) for g in reductor._gramians()],
        }
        rows.append(row)
        reduced.append((A_r, E_r, B_r, C_r))
    for row, matrices in zip(rows, reduced, strict=True):
        if matrices is not None:
            row["hinf_error"], row["hinf_converged"] = _hinf_error(system, *matrices)
            _print_row(row)
    return rows


def bench_bt(*, n0, cells, chain_n, order, gramian_tol):
    """Balanced truncation of fdm, mac and chain: ours against pyMOR's BTReductor."""
    from lowrank import SaddlePointPencil, SecondOrderPencil, SparsePencil

    installed = have_pymor()

    def with_solvers(model, maxiter):
        from pymor.solvers.matrix_equations.adi import ADILyapunovSolver
        from pymor.solvers.matrix_equations.default import MatrixEquationSolvers

        adi = ADILyapunovSolver(adi_tol=gramian_tol, adi_maxiter=maxiter)
        return model.with_(matrix_equation_solvers=MatrixEquationSolvers(lyapunov_lr=adi))

    def lti(A, B, C, E=None):
        from pymor.models.iosys import LTIModel

        return with_solvers(LTIModel.from_matrices(A, B, C, E=E), BT_MAXITER)

    def fdm():
        A, B, C = fdm_convection_diffusion(n0)
        return lambda: SparsePencil(None, A), B, C, lambda: lti(A, B, C), BT_MAXITER, {"n0": n0}

    def mac():
        E, A, J, B, C = mac_stokes(cells)
        pencil = SaddlePointPencil(E, A, J)

        def model():
            # B and C^T projected on ker J as lradi projects them: the ADI residuals of
            # pyMOR then stay in the range its bordered solves keep
            A_s, E_s, B_s, C_s = _unreduced(
                [[A, J.T], [J, None]], E, pencil.project(B), pencil.project(C.T).T
            )
            return lti(A_s, B_s, C_s, E_s)

        return lambda: SaddlePointPencil(E, A, J), B, C, model, BT_MAXITER, {"cells": cells}

    def chain():
        M, D, K, B1, C1 = triple_chain(chain_n)
        B, C = SecondOrderPencil(M, D, K).first_order(B1, C1)

        def model():
            from pymor.models.iosys import SecondOrderModel

            first_order = SecondOrderModel.from_matrices(M, D, K, B1, C1).to_lti()
            return with_solvers(first_order, BT_CHAIN_MAXITER)

        return (
            lambda: SecondOrderPencil(M, D, K),
            B,
            C,
            model,
            BT_CHAIN_MAXITER,
            {"masses": chain_n},
        )

    skipped = [] if installed else [{"peer": "pyMOR", "reason": NOT_INSTALLED}]
    records = []
    for name, build in (("fdm", fdm), ("mac", mac), ("chain", chain)):
        make_pencil, B, C, model, maxiter, extra = build()
        rows = _bt_rows(
            name,
            make_pencil,
            B,
            C,
            order=order,
            gramian_tol=gramian_tol,
            pymor_model=model if installed else lambda: None,
            maxiter=maxiter,
        )
        records.append(
            _record(
                "bt",
                B,
                C,
                rows,
                order=order,
                gramian_tol=gramian_tol,
                skipped=skipped,
                model=name,
                **extra,
            )
        )
    return records


def _dense_care_residual(A, B, C, X):
    R = A.T @ X + X @ A - X @ B @ B.T @ X + C.T @ C
    return float(np.linalg.norm(R, "fro") / np.linalg.norm(C.T @ C, "fro"))


def bench_small(*, tol, n0):
    """Small dense references: SciPy's CARE solver and SLICOT AB13DD (H-inf norm)."""
    import scipy.linalg as sla

    from lowrank import SparsePencil
    from lowrank.hinf import dense_hinf_norm, hinf_norm
    from lowrank.transfer import DescriptorSystem

    A, B, C = fdm_convection_diffusion(n0)
    Ad = A.toarray()
    rows = []
    pencil = SparsePencil(None, A)
    print(f"small (n = {A.shape[0]}): wakecontrol radi ...", flush=True)
    row = run_ours(pencil, B, C, tol=tol, method="radi")
    Z = row["Z"]
    row["dense_residual"] = _dense_care_residual(Ad, B, C, Z @ Z.T)
    rows.append(row)
    print("small: scipy.linalg.solve_continuous_are ...", flush=True)
    start, cpu = time.perf_counter(), time.process_time()
    X = sla.solve_continuous_are(Ad, B, C.T @ C, np.eye(B.shape[1]))
    seconds = time.perf_counter() - start
    rows.append(
        {
            "solver": "SciPy solve_continuous_are (dense)",
            "seconds": seconds,
            "cpu_seconds": time.process_time() - cpu,
            "rank": int(A.shape[0]),
            "dense_residual": _dense_care_residual(Ad, B, C, X),
            "X_difference": float(np.linalg.norm(X - Z @ Z.T) / np.linalg.norm(X)),
        }
    )
    for row in rows:
        row.pop("Z", None)
        row.pop("K", None)
        row["rel_residual"] = row["dense_residual"]
    hinf_rows = []
    system = DescriptorSystem(SparsePencil(None, A), B, C)
    print("small: wakecontrol hinf_norm (sparse) ...", flush=True)
    start, cpu = time.perf_counter(), time.process_time()
    ours = hinf_norm(system, rtol=1e-8)
    hinf_rows.append(
        {
            "solver": "wakecontrol hinf_norm (sparse)",
            "seconds": time.perf_counter() - start,
            "cpu_seconds": time.process_time() - cpu,
            "norm": float(ours.norm),
            "peak_frequency": float(ours.peak_frequency),
        }
    )
    start, cpu = time.perf_counter(), time.process_time()
    dense = dense_hinf_norm(Ad, B, C)
    hinf_rows.append(
        {
            "solver": "wakecontrol dense_hinf_norm",
            "norm": float(dense.norm),
            "seconds": time.perf_counter() - start,
            "cpu_seconds": time.process_time() - cpu,
            "peak_frequency": float(dense.peak_frequency),
        }
    )
    if importlib.util.find_spec("slycot") is None:
        print("small: slycot not installed: AB13DD skipped")
    else:
        import slycot

        n, m, p = Ad.shape[0], B.shape[1], C.shape[0]
        start, cpu = time.perf_counter(), time.process_time()
        gpeak, fpeak = slycot.ab13dd(
            "C", "I", "N", "Z", n, m, p, Ad, np.eye(n), B, C, np.zeros((p, m))
        )
        hinf_rows.append(
            {
                "solver": "SLICOT AB13DD (slycot)",
                "norm": float(gpeak),
                "seconds": time.perf_counter() - start,
                "cpu_seconds": time.process_time() - cpu,
                "peak_frequency": float(fpeak),
            }
        )
    return _record("small", B, C, rows, n0=n0, hinf=hinf_rows)


def _in_table_order(results):
    """Return the records in the order of `PROBLEMS` (an --append run adds at the end)."""
    order = list(PROBLEMS)
    return sorted(results["problems"], key=lambda res: order.index(res["problem"]))


def markdown_table(results):
    """Return the README table (markdown) of a results dict written by :func:`main`."""
    lines = [
        "| problem | solver | CPU s | wall s | rank or order | rel. residual or BT bound, "
        "H-inf error | CPU / ours |",
        "|---|---|---|---|---|---|---|",
    ]
    for res in _in_table_order(results):
        rows = res["rows"]
        ref = _reference(rows)
        problem = f"{res['problem']} {res['model']}" if "model" in res else res["problem"]
        name = f"{problem} (n = {res['n']}, m = {res['m']}, p = {res['p']})"
        for row in rows:
            if not row.get("ok", True):
                status = row.get("status", "failed")
                lines.append(f"| {name} | {row['solver']} | {status} | | | | |")
                continue
            ratio = f"{row['cpu_seconds'] / ref['cpu_seconds']:.2f}" if ref else ""
            size, accuracy = _accuracy(row)
            lines.append(
                f"| {name} | {row['solver']} | {row['cpu_seconds']:.2f} | {row['seconds']:.2f} "
                f"| {size.split()[1]} | {accuracy.removeprefix('rel. residual ')} | {ratio} |"
            )
        for row in res.get("hinf", []):
            lines.append(
                f"| {name}, H-inf norm | {row['solver']} | {row['cpu_seconds']:.2f} | "
                f"{row['seconds']:.2f} | | norm {row['norm']:.10g} | |"
            )
        for skip in res.get("skipped", []):
            lines.append(f"| {name} | {skip['peer']} | not run: {skip['reason']} | | | | |")
    return "\n".join(lines)


def best_peer_table(results):
    """Return a markdown table: per problem our first row's CPU s against the fastest peer's.

    Peers that failed or stopped short of their own tolerance do not count.
    """
    lines = [
        "| problem | ours | CPU s | fastest peer | CPU s | peer / ours |",
        "|---|---|---|---|---|---|",
    ]
    for res in _in_table_order(results):
        ref = _reference(res["rows"])
        peers = [
            r
            for r in res["rows"]
            if r.get("ok", True)
            and r.get("converged", True)
            and not r["solver"].startswith("wakecontrol")
        ]
        if ref is None or not peers:
            continue
        best = min(peers, key=lambda r: r["cpu_seconds"])
        problem = f"{res['problem']} {res['model']}" if "model" in res else res["problem"]
        lines.append(
            f"| {problem} | {ref['solver']} | {ref['cpu_seconds']:.2f} | {best['solver']} "
            f"| {best['cpu_seconds']:.2f} | {best['cpu_seconds'] / ref['cpu_seconds']:.2f} |"
        )
    return "\n".join(lines)


#: Each problem's runner: the parsed arguments (with ``nu`` of the external model and the
#: ``pymess`` python added) to its JSON records.
PROBLEMS = {
    "external": lambda a: [
        bench_external(tol=a.tol, nu=a.nu, pymess=a.pymess, timeout=a.peer_timeout)
    ],
    "fdm": lambda a: [bench_fdm(tol=a.tol, n0=a.n0, pymess=a.pymess, timeout=a.peer_timeout)],
    "mac": lambda a: [
        bench_mac(tol=a.tol, cells=a.cells, pymess=a.pymess, timeout=a.peer_timeout)
    ],
    "chain": lambda a: [
        bench_chain(tol=a.tol, n=a.chain_n, pymess=a.pymess, timeout=a.peer_timeout)
    ],
    "index1": lambda a: [
        bench_index1(tol=a.tol, buses=a.buses, pymess=a.pymess, timeout=a.peer_timeout)
    ],
    "bt": lambda a: bench_bt(
        n0=a.n0, cells=a.cells, chain_n=a.chain_n, order=a.bt_order, gramian_tol=a.gramian_tol
    ),
    "small": lambda a: [bench_small(tol=a.tol, n0=a.n0_small)],
}


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--setup", action="store_true", help="create the peer environments")
    parser.add_argument("--table", metavar="JSON", help="print the markdown table of a result")
    parser.add_argument(
        "--problems",
        nargs="+",
        default=list(PROBLEMS),
        choices=list(PROBLEMS),
        help="test problems (module docstring)",
    )
    parser.add_argument(
        "--tol",
        type=float,
        default=1e-10,
        help="residual tolerance of our solvers and the peers (relative Riccati residual)",
    )
    add_flow_arguments(parser, u_max=False)
    parser.add_argument(
        "--n0", type=int, default=100, help="grid of the fdm and bt problems (n = n0^2)"
    )
    parser.add_argument(
        "--cells", type=int, default=100, help="cells per side of the mac and bt problems"
    )
    parser.add_argument(
        "--chain-n", type=int, default=1000, help="masses per chain of the chain and bt problems"
    )
    parser.add_argument("--buses", type=int, default=6000, help="buses of the index1 problem")
    parser.add_argument("--bt-order", type=int, default=20, help="reduced order of the bt problem")
    parser.add_argument(
        "--gramian-tol",
        type=float,
        default=1e-10,
        help="Lyapunov residual tolerance of both balanced truncations (bt)",
    )
    parser.add_argument(
        "--n0-small",
        type=int,
        default=20,
        help="grid of the small dense problem (SciPy CARE, AB13DD)",
    )
    parser.add_argument(
        "--peer-timeout",
        type=float,
        default=600.0,
        help="seconds after which a PyM.E.S.S. run is stopped (it does not converge on external)",
    )
    parser.add_argument(
        "--out", default="results/peers.json", metavar="FILE", help="JSON result file"
    )
    parser.add_argument(
        "--append",
        action="store_true",
        help="keep the other problems of an existing --out file (same --tol and --threads) "
        "and replace those run now",
    )
    parser.add_argument(
        "--pymess",
        action="store_true",
        dest="with_pymess",
        help="run PyM.E.S.S. too, in the python of its venv (--setup creates it)",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log every iteration")
    add_threads_argument(parser)
    args = parser.parse_args(argv)
    params = flow_parameters(parser, args)  # of the external problem, the FEniCS model
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s %(name)s: %(message)s",
    )
    if args.verbose:
        logging.getLogger("pymor").setLevel(logging.WARNING)
    with limit_threads(args.threads):
        if args.setup:
            setup()
            return
        if args.table:
            results = json.loads(Path(args.table).read_text())
            print(markdown_table(results))
            print()
            print(best_peer_table(results))
            return
        args.pymess, args.nu = pymess_python() if args.with_pymess else None, params.nu
        if args.with_pymess and args.pymess is None:
            parser.error(
                f"--pymess: no python that imports pymess at {pymess_location()}; create it "
                "with --setup, or set WAKECONTROL_PYMESS_PYTHON to one"
            )
        print(
            f"PyM.E.S.S.: {args.pymess or NOT_REQUESTED}; pyMOR: "
            f"{'available' if have_pymor() else 'not installed'}; BLAS threads: {args.threads}"
        )
        results = {
            "tol": args.tol,
            "equation": "LQG control (trans=True, beta=1)",
            "blas_threads": args.threads,
            "problems": [],
        }
        if args.append and Path(args.out).is_file():
            earlier = json.loads(Path(args.out).read_text())
            for key in ("tol", "blas_threads"):
                if earlier.get(key) != results[key]:
                    parser.error(
                        f"--append: {args.out} has {key} = {earlier.get(key)!r}, this run "
                        f"{results[key]!r}; append only runs with the same settings"
                    )
            results["problems"] = [
                res for res in earlier["problems"] if res["problem"] not in args.problems
            ]
        _warm_up()
        for problem in args.problems:
            for res in PROBLEMS[problem](args):
                results["problems"].append(res)
                print(f"{problem}: n = {res['n']}, m = {res['m']}, p = {res['p']}")
                ref = _reference(res["rows"])
                for row in res["rows"]:
                    _print_row(row, ref)
                for row in res.get("hinf", []):
                    print(
                        f"  {row['solver']:<44} {row['cpu_seconds']:8.2f} s CPU  H-inf norm "
                        f"{row['norm']:.10g} at w = {row['peak_frequency']:.6g}"
                    )
            # written after every problem, so a run stopped later keeps what it measured
            Path(args.out).parent.mkdir(parents=True, exist_ok=True)
            Path(args.out).write_text(json.dumps(results, indent=2, default=float))
        print(markdown_table(results))
        print(best_peer_table(results))
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
