r"""Test problems with a known discretization from the literature (as ``pyamg.gallery``).

The tests, the docs and the benchmarks use them; each returns sparse matrices.

:func:`mac_stokes` is the marker-and-cell (MAC) scheme of Harlow and Welch, "Numerical
calculation of time-dependent viscous incompressible flow of fluid with free surface",
Phys. Fluids 8 (1965), on the unit square: a Stokes or Oseen index-2 pencil
``E v' = A v + J^T p, 0 = J v`` with a few localized inputs and outputs, a saddle-point
system of a different kind than the Taylor-Hood matrices of ``fem`` (integer stencils,
exact cancellations, a divergence with four entries per row).

:func:`fdm_convection_diffusion` is the 2D convection-diffusion operator of M.E.S.S.'s
``fdm_2d_matrix`` (a stable ODE-type system, ``E = I``).

:func:`triple_chain` is the triple chain oscillator of Truhar and Veselic, "An efficient
method for estimating the optimal dampers' viscosity for linear vibrating systems using
Lyapunov equations", SIAM J. Matrix Anal. Appl. 31 (2009), Example 2: a second-order
system ``M x'' + D x' + K x = B u`` for `lowrank.SecondOrderPencil`.

:func:`power_network` is the linearized structure-preserving power system model of
Bergen and Hill, "A structure preserving model for power system stability analysis",
IEEE Trans. PAS 100 (1981): swing equations of the generators on a DC power-flow
network, a semi-explicit index-1 system for `lowrank.Index1Pencil`.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

__all__ = [
    "clustered_modes",
    "fdm_convection_diffusion",
    "mac_stokes",
    "power_network",
    "triple_chain",
]

PATCH_HALF_WIDTH = 0.08  # half side of the square actuator and sensor patches


def _second_difference(size, ghost):
    """Return the 1-D second difference ``u[i-1] - 2 u[i] + u[i+1]`` (CSR).

    The values beyond both ends are ``ghost`` times the end value (0: the wall lies on
    the grid, -1: half a cell beyond the end, no-slip by reflection).
    """
    T = sp.diags([np.ones(size - 1), -2.0 * np.ones(size), np.ones(size - 1)], [-1, 0, 1])
    return sp.csr_matrix(T + sp.diags([[ghost] + [0.0] * (size - 2) + [ghost]], [0]))


def _first_differences(size, ghost):
    """Return the 1-D backward and forward differences ``u[i] - u[i-1]``, ``u[i+1] - u[i]``.

    Ends as in :func:`_second_difference`.
    """
    ones = np.ones(size)
    backward = sp.diags([-ones[1:], ones], [-1, 0]).tolil()
    forward = sp.diags([-ones, ones[1:]], [0, 1]).tolil()
    backward[0, 0] -= ghost
    forward[-1, -1] += ghost
    return sp.csr_matrix(backward), sp.csr_matrix(forward)


def _component(n, h, normal_x, points, nu, wind, convection):
    """Return ``nu L - N(w)`` on one velocity component, lexicographic (x fastest).

    ``normal_x``: the component is normal to the walls x = 0, 1 (u: n - 1 unknowns in
    x, n in y; v the other way round).  No-slip: the normal walls lie on the grid
    (value 0 there), the tangential ones half a cell beyond the last unknown (ghost
    value minus the unknown's).
    """
    ghosts = (0.0, -1.0) if normal_x else (-1.0, 0.0)
    sizes = (n - 1, n) if normal_x else (n, n - 1)
    Ix, Iy = sp.identity(sizes[0]), sp.identity(sizes[1])
    laplacian = sp.kron(Iy, _second_difference(sizes[0], ghosts[0])) + sp.kron(
        _second_difference(sizes[1], ghosts[1]), Ix
    )
    A = (nu / h**2) * laplacian
    w = [] if wind is None else wind(*points)
    for k, (size, ghost, wk) in enumerate(zip(sizes, ghosts, w, strict=False)):
        wk = np.broadcast_to(np.asarray(wk, dtype=float), points[0].shape)
        backward, forward = _first_differences(size, ghost)
        backward, forward = (
            (sp.kron(Iy, backward), sp.kron(Iy, forward))
            if k == 0
            else (sp.kron(backward, Ix), sp.kron(forward, Ix))
        )
        if convection == "central":
            A = A - sp.diags(wk / (2 * h)) @ (backward + forward)
        else:  # upwind: the difference towards where the wind comes from
            A = A - sp.diags(np.maximum(wk, 0) / h) @ backward
            A = A - sp.diags(np.minimum(wk, 0) / h) @ forward
    A = sp.csr_matrix(A)
    A.eliminate_zeros()  # sp.diags pads its shorter diagonals with stored zeros
    return A


def _patch_columns(x, y, centres, h):
    """Return (len(x), len(centres)) indicators of the points in square patches.

    A patch holds the points within ``max(PATCH_HALF_WIDTH, h)`` of its centre in both
    coordinates (so coarse grids get points too).
    """
    r = max(PATCH_HALF_WIDTH, h) * (1 + 1e-12)
    columns = [(np.abs(x - cx) <= r) & (np.abs(y - cy) <= r) for cx, cy in centres]
    return np.array(columns, dtype=float).T


def mac_stokes(n_cells, *, nu=1.0, wind=None, convection="central", m=5, p=5):
    r"""Return the MAC (Harlow and Welch 1965) Stokes or Oseen pencil on the unit square.

    Uniform ``n x n`` cells of width ``h = 1 / n``; velocities on the cell faces (``u``
    at the vertical faces ``(i h, (j + 1/2) h)``, ``v`` at the horizontal faces
    ``((i + 1/2) h, j h)``), pressures at the cell centres.  No-slip walls are
    eliminated: the wall-normal component is zero on the wall faces, the tangential
    one is reflected across the wall (ghost value ``-u``).  The system

    .. math:: E \dot v = A v + J^T p + B f, \quad 0 = J v, \quad y = C v

    has ``E = I``, ``A = nu L - N(w)`` with ``L`` the 5-point Laplacian of each
    component and ``N(w) u = (w . grad) u`` the discrete convection by a given wind
    ``w`` (evaluated at each velocity unknown; central or first-order upwind
    differences), and ``J`` the discrete divergence ``(u_e - u_w + v_n - v_s) / h`` of
    every cell but the first (cell ``(0, 0)``, whose row is the negated sum of the
    others: ``J^T`` annihilates constant pressures, so all ``n^2`` rows have rank
    ``n^2 - 1``).  For ``wind=None`` (Stokes) ``A`` is symmetric negative definite.

    Inputs: ``m`` horizontal body forces, each the indicator of the ``u`` unknowns in a
    square patch (half side ``max(0.08, h)``) centred on the line ``y = 1/4``;
    outputs: ``p`` averages of ``v`` over such patches on ``y = 3/4``; centres at
    ``x = 0.2 ... 0.8`` evenly (0.5 for a single one).

    Parameters
    ----------
    n_cells : int
        Cells per side, at least 3.
    nu : float
        Viscosity, positive.
    wind : callable or None
        ``wind(x, y) -> (w1, w2)`` for arrays of points (scalars broadcast); None for
        Stokes.
    convection : {"central", "upwind"}
        Differences of the convection term (ignored for Stokes).
    m, p : int
        Numbers of inputs and outputs, positive.

    Returns
    -------
    E, A : (n_v, n_v) scipy.sparse.csr_matrix
        ``n_v = 2 n (n - 1)`` (``n (n - 1)`` values of ``u`` first, then of ``v``, each
        lexicographic with x fastest); 19,800 for ``n = 100``.
    J : (n^2 - 1, n_v) scipy.sparse.csr_matrix
        Full row rank; 9,999 rows for ``n = 100``.
    B : (n_v, m) ndarray
    C : (p, n_v) ndarray
    """
    if not (isinstance(n_cells, int | np.integer) and n_cells >= 3):
        raise ValueError(f"n_cells must be an integer >= 3, got {n_cells!r}")
    if not nu > 0:
        raise ValueError(f"nu must be positive, got {nu}")
    if convection not in ("central", "upwind"):
        raise ValueError(f"convection must be 'central' or 'upwind', got {convection!r}")
    for name, k in (("m", m), ("p", p)):
        if not (isinstance(k, int | np.integer) and k >= 1):
            raise ValueError(f"{name} must be a positive integer, got {k!r}")
    if wind is not None and not callable(wind):
        raise TypeError(f"wind must be a callable wind(x, y) -> (w1, w2) or None, got {wind!r}")
    n = int(n_cells)
    h = 1.0 / n
    faces, centres = np.arange(1, n) * h, (np.arange(n) + 0.5) * h
    u_points = [c.ravel() for c in np.meshgrid(faces, centres)]  # x fastest
    v_points = [c.ravel() for c in np.meshgrid(centres, faces)]
    A = sp.block_diag(
        [
            _component(n, h, True, u_points, nu, wind, convection),
            _component(n, h, False, v_points, nu, wind, convection),
        ],
        format="csr",
    )
    # cell i of a row of n cells: east face i + 1 minus west face i (wall faces dropped)
    face_difference = sp.diags([-np.ones(n - 1), np.ones(n - 1)], [-1, 0], shape=(n, n - 1))
    divergence = sp.hstack(
        [sp.kron(sp.identity(n), face_difference), sp.kron(face_difference, sp.identity(n))]
    )
    J = sp.csr_matrix(divergence / h)[1:]
    J.eliminate_zeros()  # stored zeros would be false edges of the matrix graph
    n_u = n * (n - 1)
    E = sp.identity(2 * n_u, format="csr")

    def spread(k, y):
        return [(x, y) for x in (np.linspace(0.2, 0.8, k) if k > 1 else [0.5])]

    B = np.zeros((2 * n_u, m))
    B[:n_u] = _patch_columns(*u_points, spread(m, 0.25), h)
    sensors = _patch_columns(*v_points, spread(p, 0.75), h)
    C = np.zeros((p, 2 * n_u))
    C[:, n_u:] = (sensors / sensors.sum(axis=0)).T
    return E, A, J, B, C


def fdm_convection_diffusion(n0=100):
    r"""2D convection-diffusion by central finite differences on the unit square.

    ``A u = Laplace u - 10 x u_x - 100 y u_y`` with homogeneous Dirichlet conditions on an
    ``n0 x n0`` interior grid (``h = 1 / (n0 + 1)``, x the fast index), the operator of
    M.E.S.S.'s ``fdm_2d_matrix(n0, '10*x', '100*y', '0')``; stable.  ``B`` (n, 2): indicators
    of ``x in (0.1, 0.3]`` and ``x in (0.7, 0.9]``; ``C`` (2, n): of ``y`` in the same
    intervals.

    Returns
    -------
    A : (n, n) csr_matrix
    B : (n, 2) ndarray
    C : (2, n) ndarray
    """
    h = 1.0 / (n0 + 1)
    t = np.arange(1, n0 + 1) * h
    X, Y = np.meshgrid(t, t)  # X varies fastest along the flattened index
    x, y = X.ravel(), Y.ravel()
    one = np.ones(n0)
    second = sp.diags([one[:-1], -2 * one, one[:-1]], [-1, 0, 1]) / h**2
    first = sp.diags([-one[:-1], one[:-1]], [-1, 1]) / (2 * h)
    eye = sp.identity(n0)
    laplace = sp.kron(eye, second) + sp.kron(second, eye)
    dx, dy = sp.kron(eye, first), sp.kron(first, eye)
    A = laplace - sp.diags(10 * x) @ dx - sp.diags(100 * y) @ dy
    B = np.column_stack([(0.1 < x) & (x <= 0.3), (0.7 < x) & (x <= 0.9)]).astype(float)
    C = np.vstack([(0.1 < y) & (y <= 0.3), (0.7 < y) & (y <= 0.9)]).astype(float)
    return sp.csr_matrix(A), B, C


def _positive_triple(name, values):
    values = np.asarray(values, dtype=float)
    if values.shape != (3,) or not np.all(np.isfinite(values) & (values > 0)):
        raise ValueError(f"{name} must be three positive numbers, one per chain, got {values!r}")
    return values


def _unit_columns(name, masses, size):
    """Return the (size, len(masses)) columns of the identity at ``masses``."""
    index = np.asarray(masses)
    if not (
        index.ndim == 1
        and index.size > 0
        and np.issubdtype(index.dtype, np.integer)
        and np.all((0 <= index) & (index < size))
    ):
        raise ValueError(
            f"{name} must be a nonempty sequence of mass indices in [0, {size}), got {masses!r}"
        )
    X = np.zeros((size, index.size))
    X[index, np.arange(index.size)] = 1.0
    return X


def triple_chain(
    n,
    *,
    masses=(1.0, 2.0, 3.0),
    stiffness=(10.0, 20.0, 1.0),
    alpha=0.01,
    beta=0.01,
    viscosity=5.0,
    common_mass=10.0,
    common_stiffness=50.0,
    inputs=None,
    outputs=None,
):
    r"""The triple chain mass-spring-damper oscillator of Truhar and Veselic.

    Three chains of ``n`` masses each, chain ``i`` of masses ``masses[i]`` joined by
    springs ``stiffness[i]``; the first mass of every chain is tied to a wall, the last
    one to a common mass ``common_mass`` (by a spring ``stiffness[i]`` each), itself tied
    to the wall by a spring ``common_stiffness``.  Positions are numbered chain after
    chain (first mass first), the common mass last.  So ``M`` is diagonal and

    .. math:: K = \begin{bmatrix} k_1 T & & & -k_1 e_n \\ & k_2 T & & -k_2 e_n \\
              & & k_3 T & -k_3 e_n \\ -k_1 e_n^T & -k_2 e_n^T & -k_3 e_n^T &
              k_1 + k_2 + k_3 + k_0 \end{bmatrix}, \quad T = \mathrm{tridiag}(-1, 2, -1),

    both symmetric positive definite.  The damping is the Rayleigh (proportional)
    internal damping ``alpha M + beta K`` plus three viscous dampers of viscosity
    ``viscosity`` grounding masses ``0``, ``n - 1`` and ``2 n`` (first and last of chain
    1, first of chain 3).  ``D`` is then symmetric positive definite for positive
    ``alpha``, so every eigenvalue of the first-order form has a negative real part.

    Published values: the masses (1, 2, 3), 10 and stiffnesses (10, 20, 1), 50 are
    those of Truhar and Veselic's Example 2 (as the M-M.E.S.S. generator
    ``triplechain_MSD`` records them, with its damper positions).  Their internal damping
    is the modal ``0.02 * 2 M^{1/2} (M^{-1/2} K M^{-1/2})^{1/2} M^{1/2}``, a dense
    matrix; the Rayleigh damping with ``alpha = beta = 0.01`` and ``viscosity = 5`` here
    is the sparse parametrization of J. Saak's dissertation (TU Chemnitz, 2009), used in
    the second-order benchmarks of Saak and Benner with ``n = 150`` (dimension 451) and
    the single input and position output ``B = C_1^T`` of all ones, which
    ``inputs=None``, ``outputs=None`` give.

    Parameters
    ----------
    n : int
        Masses per chain, at least 2 (the dampers on masses ``0`` and ``n - 1`` are
        distinct).
    masses, stiffness : sequence of 3 float
        Mass and spring stiffness of each chain, positive.
    alpha, beta : float
        Rayleigh coefficients of ``D = alpha M + beta K + dampers``, nonnegative.
    viscosity : float
        Viscosity of each of the three dampers, nonnegative.
    common_mass, common_stiffness : float
        The common mass and its spring to the wall, positive.
    inputs, outputs : sequence of int or None
        Masses a force acts on (one column of ``B`` each) and whose positions are
        measured (one row of ``C_1`` each); None for the single all-ones column (row).

    Returns
    -------
    M, D, K : (3 n + 1, 3 n + 1) scipy.sparse.csr_matrix
        Symmetric; ``M`` diagonal, ``K`` positive definite.
    B : (3 n + 1, m) ndarray
    C1 : (p, 3 n + 1) ndarray
        Output of the positions (the system has no velocity output).
    """
    if not (isinstance(n, int | np.integer) and n >= 2):
        raise ValueError(f"n must be an integer >= 2 (masses per chain), got {n!r}")
    masses = _positive_triple("masses", masses)
    stiffness = _positive_triple("stiffness", stiffness)
    for name, value in (("common_mass", common_mass), ("common_stiffness", common_stiffness)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be positive, got {value!r}")
    for name, value in (("alpha", alpha), ("beta", beta), ("viscosity", viscosity)):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be nonnegative, got {value!r}")
    n = int(n)
    size = 3 * n + 1
    M = sp.diags(np.append(np.repeat(masses, n), common_mass), format="csr")
    T = sp.diags([-np.ones(n - 1), 2.0 * np.ones(n), -np.ones(n - 1)], [-1, 0, 1])
    ends = np.arange(1, 4) * n - 1  # the last mass of each chain, next to the common one
    coupling = sp.csr_matrix((-stiffness, (ends, np.full(3, size - 1))), shape=(size, size))
    K = sp.block_diag(
        [k * T for k in stiffness] + [np.array([[stiffness.sum() + common_stiffness]])]
    )
    K = sp.csr_matrix(K + coupling + coupling.T)
    dampers = sp.csr_matrix(
        (np.full(3, float(viscosity)), ([0, n - 1, 2 * n], [0, n - 1, 2 * n])),
        shape=(size, size),
    )
    D = sp.csr_matrix(alpha * M + beta * K + dampers)
    B = np.ones((size, 1)) if inputs is None else _unit_columns("inputs", inputs, size)
    C1 = np.ones((1, size)) if outputs is None else _unit_columns("outputs", outputs, size).T
    return M, D, K, B, C1


SYSTEM_FREQUENCY = 2 * np.pi * 60  # rad/s, of the per-unit inertia M = 2 H / omega_s


def power_network(n_buses, *, seed=0, damping=10.0, m=2, p=2):
    r"""A linearized structure-preserving power network (Bergen and Hill 1981).

    A random but seeded transmission network: ``n_buses`` buses on a ring plus
    ``n_buses // 4`` random chords, line susceptances ``b = 1 / x`` with reactances
    ``x`` uniform in [0.05, 0.3] pu; bus 0 is tied to an infinite bus (the angle
    reference, reactance 0.1 pu), which removes the rotational zero eigenvalue of the
    swing equations.  ``n_g = max(1, n_buses // 3)`` buses (seeded random choice) carry
    one generator each, connected through its transient reactance ``x'_d`` (uniform in
    [0.2, 0.4] pu, susceptance ``y = 1 / x'_d``) from its internal EMF node; loads are
    constant power (the DC power flow: lossless lines, unit voltages, angles small).
    The linearized equations (Bergen and Hill's model with frequency-independent loads;
    Kundur, "Power System Stability and Control", 1994, ch. 12, for the classical
    generator model and the DC flow) are, for generator ``i`` at bus ``k(i)`` and every
    bus ``k``,

    .. math:: \dot\delta_i = \omega_i, \qquad
              M_i \dot\omega_i = -D_i \omega_i - y_i (\delta_i - \theta_{k(i)}) + u_i,

              0 = -\sum_j b_{kj} (\theta_k - \theta_j) - b_{k0} \theta_k
                  - \sum_{k(i) = k} y_i (\theta_k - \delta_i),

    with rotor angle and speed deviations ``delta``, ``omega`` (rad, rad/s), bus angles
    ``theta``, inertia ``M_i = 2 H_i / omega_s`` (``H_i`` uniform in [2, 8] s,
    ``omega_s = 2 pi 60``), damping ``D_i = damping / omega_s`` (pu power per pu speed;
    the default 10 stands for the damper windings and a governor's droop) and inputs
    ``u_i`` the mechanical power (pu) of ``m`` generators.  So ``x1 = [delta; omega]``
    (``n1 = 2 n_g``), ``x2 = theta`` (``n2 = n_buses``),

    .. math:: E_{11} = \begin{bmatrix} I & \\ & M \end{bmatrix}, \quad
              A_{11} = \begin{bmatrix} 0 & I \\ -Y & -D \end{bmatrix}, \quad
              A_{12} = \begin{bmatrix} 0 \\ Y \Gamma^T \end{bmatrix}, \quad
              A_{21} = \begin{bmatrix} \Gamma Y & 0 \end{bmatrix}, \quad
              A_{22} = -(L + \mathrm{diag}(b_0) + \Gamma Y \Gamma^T),

    ``Y = diag(y)``, ``Gamma`` (n_buses, n_g) the generator-to-bus incidence and ``L``
    the weighted Laplacian of the lines.  ``-A22`` is the grounded Laplacian of a
    connected graph, positive definite (index 1), and the Schur complement is the swing
    system ``M delta'' + D delta' + K delta = u`` with ``K`` the Kron reduction of the
    grounded network onto the internal nodes, positive definite: asymptotically stable.

    Parameters
    ----------
    n_buses : int
        Number of buses, at least 3.
    seed : int
        Seed of the network, the generators' places and their parameters.
    damping : float
        ``D_i omega_s`` of every generator, positive.
    m, p : int
        Inputs (mechanical power of generators ``0 .. m-1``) and outputs (speeds of the
        last ``p`` generators), each between 1 and ``n_g``.

    Returns
    -------
    E11, A11 : (2 n_g, 2 n_g) scipy.sparse.csr_matrix
    A12 : (2 n_g, n_buses) scipy.sparse.csr_matrix
    A21 : (n_buses, 2 n_g) scipy.sparse.csr_matrix
    A22 : (n_buses, n_buses) scipy.sparse.csr_matrix
        Symmetric negative definite.
    B : (2 n_g, m) ndarray
        On the differential states only (``B2 = 0``): the ODE's ``B_hat = B``.
    C : (p, 2 n_g) ndarray
        On the differential states only (``C2 = 0``): ``C_hat = C``, no feedthrough.
        Pass ``B`` and ``C`` to the solvers on ``Index1Pencil(E11, A11, A12, A21, A22)``
        as they are (or ``[B; 0]``, ``[C, 0]`` to `Index1Pencil.system`).
    """
    if not (isinstance(n_buses, int | np.integer) and n_buses >= 3):
        raise ValueError(f"n_buses must be an integer >= 3, got {n_buses!r}")
    if not (np.isfinite(damping) and damping > 0):
        raise ValueError(f"damping must be positive, got {damping!r}")
    n_buses = int(n_buses)
    n_g = max(1, n_buses // 3)
    for name, k in (("m", m), ("p", p)):
        if not (isinstance(k, int | np.integer) and 1 <= k <= n_g):
            raise ValueError(
                f"{name} must be an integer in [1, {n_g}] (the generators of {n_buses} "
                f"buses), got {k!r}"
            )
    rng = np.random.default_rng(seed)
    ring = [(k, (k + 1) % n_buses) for k in range(n_buses)]
    # chords join buses at least two apart on the ring, no duplicates
    chords = set()
    while len(chords) < n_buses // 4 and n_buses > 3:
        i, j = sorted(rng.choice(n_buses, size=2, replace=False))
        if 1 < j - i < n_buses - 1:
            chords.add((int(i), int(j)))
    lines = np.array(ring + sorted(chords))
    b = 1.0 / rng.uniform(0.05, 0.3, len(lines))
    rows = np.tile(np.arange(len(lines)), 2)
    signs = np.repeat([1.0, -1.0], len(lines))
    incidence = sp.csr_matrix((signs, (rows, lines.T.ravel())), shape=(len(lines), n_buses))
    laplacian = incidence.T @ sp.diags(b) @ incidence
    ground = np.zeros(n_buses)
    ground[0] = 1.0 / 0.1
    buses = np.sort(rng.choice(n_buses, size=n_g, replace=False))
    y = 1.0 / rng.uniform(0.2, 0.4, n_g)
    inertia = 2 * rng.uniform(2.0, 8.0, n_g) / SYSTEM_FREQUENCY
    Gamma = sp.csr_matrix((np.ones(n_g), (buses, np.arange(n_g))), shape=(n_buses, n_g))
    Y = sp.diags(y)
    eye = sp.identity(n_g)
    E11 = sp.block_diag([eye, sp.diags(inertia)], format="csr")
    A11 = sp.bmat([[None, eye], [-Y, -(damping / SYSTEM_FREQUENCY) * eye]], format="csr")
    A12 = sp.bmat([[sp.csr_matrix((n_g, n_buses))], [Y @ Gamma.T]], format="csr")
    A21 = sp.bmat([[Gamma @ Y, sp.csr_matrix((n_buses, n_g))]], format="csr")
    A22 = sp.csr_matrix(-(laplacian + sp.diags(ground) + Gamma @ Y @ Gamma.T))
    for X in (E11, A11, A12, A21, A22):
        X.eliminate_zeros()
    B = np.zeros((2 * n_g, m))
    B[n_g + np.arange(m), np.arange(m)] = 1.0
    C = np.zeros((p, 2 * n_g))
    C[np.arange(p), n_g + np.arange(n_g - p, n_g)] = 1.0
    return E11, A11, A12, A21, A22, B, C


def clustered_modes(
    pairs,
    *,
    n=200,
    band=(900.0, 1100.0),
    damping=-1e-3,
    extra=(),
    descriptor=False,
    m=2,
    p=2,
    seed=0,
):
    """Return ``(E, A, B, C)``: lightly damped modes crowded in a frequency band.

    ``pairs`` eigenvalue pairs ``damping +- i w`` with ``w`` evenly in ``band``, the
    pairs ``extra`` (complex numbers ``z`` for ``z, conj(z)``), and well damped real
    eigenvalues ``-geomspace(1, 1e3)`` for the other states, in a random orthonormal
    basis; with ``descriptor`` the pencil ``(E, E A_0)`` of a random symmetric positive
    definite ``E`` (eigenvalues 0.5 to 2), whose eigenvalues are those of ``A_0``.  The
    hard spectra for the stability test and the H-inf norm: a pole pair of damping
    ratio 1e-7 among the cluster has a peak of ``sigma_max(G(i w))`` of width
    ``2 |Re lambda|`` that a coarse search misses.

    Returns
    -------
    E : (n, n) CSR matrix
    A : (n, n) CSR matrix
    B : (n, m) ndarray
    C : (p, n) ndarray
    """
    rng = np.random.default_rng(seed)
    modes = [complex(damping, w) for w in np.linspace(*band, pairs)] + [complex(z) for z in extra]
    blocks = [np.array([[z.real, z.imag], [-z.imag, z.real]]) for z in modes]
    blocks.append(np.diag(-np.geomspace(1.0, 1e3, n - 2 * len(modes))))
    A0 = np.zeros((n, n))
    i = 0
    for block in blocks:
        A0[i : i + len(block), i : i + len(block)] = block
        i += len(block)
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    A0 = Q @ A0 @ Q.T
    E = np.eye(n)
    if descriptor:
        U, _ = np.linalg.qr(rng.standard_normal((n, n)))
        E = U @ np.diag(np.geomspace(0.5, 2.0, n)) @ U.T
    B, C = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    return sp.csr_matrix(E), sp.csr_matrix(E @ A0), B, C
