import numpy as np
import pytest
import skfem

import fem
from fem import mesh as meshes


@pytest.fixture(scope="module")
def mesh():
    return fem.cylinder_mesh(0)


def _angles(points):
    return np.degrees(np.arctan2(points[1] - meshes.CENTER[1], points[0] - meshes.CENTER[0]))


def test_cache_dir_follows_environment(tmp_path, monkeypatch):
    monkeypatch.setenv("WAKECONTROL_CACHE", str(tmp_path / "x"))
    assert fem.cache_dir() == tmp_path / "x"
    assert fem.cache_dir().is_dir()


def test_named_boundaries_and_subdomains(mesh):
    assert set(meshes.BOUNDARIES) <= set(mesh.boundaries)
    for name in ("fluid", "sensor1", "sensor2", "sensor3", "sensors"):
        assert mesh.subdomains[name].size > 0
    # Every boundary facet has exactly one name.
    named = np.concatenate([mesh.boundaries[name] for name in meshes.BOUNDARIES])
    assert np.array_equal(np.sort(named), np.sort(mesh.boundary_facets()))
    mid = mesh.p[:, mesh.facets].mean(axis=1)
    assert np.allclose(mid[0, mesh.boundaries["inlet"]], 0.0)
    assert np.allclose(mid[0, mesh.boundaries["outlet"]], meshes.LENGTH)


def test_slit_ends_are_vertices(mesh):
    for name, (a0, a1) in meshes.SLITS.items():
        nodes = np.unique(mesh.facets[:, mesh.boundaries[name]])
        angles = _angles(mesh.p[:, nodes])
        assert angles.min() == pytest.approx(a0, abs=1e-9)
        assert angles.max() == pytest.approx(a1, abs=1e-9)
    cylinder_nodes = np.unique(mesh.facets[:, mesh.boundaries["cylinder"]])
    angles = _angles(mesh.p[:, cylinder_nodes])
    inside_slits = [
        (angles > a0 + 1e-9) & (angles < a1 - 1e-9) for a0, a1 in meshes.SLITS.values()
    ]
    assert not np.any(inside_slits)


def test_curved_cylinder_and_exact_areas(mesh):
    basis = skfem.Basis(mesh, skfem.ElementTriP2(), intorder=4)
    area = skfem.Functional(lambda w: 1.0 + 0.0 * w.x[0]).assemble(basis)
    exact = meshes.LENGTH * meshes.HEIGHT - np.pi * meshes.RADIUS**2
    # Quadratic boundary: the area error is far below that of the inscribed polygon.
    n = sum(mesh.boundaries[name].size for name in ("cylinder", "slit1", "slit2"))
    polygon = np.pi * meshes.RADIUS**2 - n / 2 * meshes.RADIUS**2 * np.sin(2 * np.pi / n)
    assert abs(area - exact) < 1e-3 * polygon
    for k, (x0, x1, y0, y1) in enumerate(meshes.SENSOR_STRIPS):
        sub = skfem.Basis(mesh, skfem.ElementTriP1(), elements=mesh.subdomains[f"sensor{k + 1}"])
        strip = skfem.Functional(lambda w: 1.0 + 0.0 * w.x[0]).assemble(sub)
        assert strip == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-12)


def test_levels_double_and_are_deterministic():
    sizes = []
    for level in (0, 1):
        m = fem.cylinder_mesh(level, cache=False)
        sizes.append(m.t.shape[1])
        cached = fem.cylinder_mesh(level)
        again = fem.cylinder_mesh(level)
        assert np.array_equal(cached.doflocs, m.doflocs)
        assert np.array_equal(again.t, m.t)
    assert 1.7 < sizes[1] / sizes[0] < 2.3


@pytest.mark.parametrize("level", [-1, 9, 1.5, "2", True])
def test_unknown_level(level):
    with pytest.raises(ValueError, match="unknown mesh level"):
        fem.cylinder_mesh(level)


def test_meshing_keeps_the_signal_handlers():
    import os
    import signal

    caught = []
    sigint = signal.getsignal(signal.SIGINT)  # SIG_IGN in a background job
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: caught.append(signum))
    try:
        fem.cylinder_mesh(0, cache=False)  # gmsh resets SIGTERM in C
        os.kill(os.getpid(), signal.SIGTERM)
        assert caught == [signal.SIGTERM]
        assert signal.getsignal(signal.SIGINT) is sigint
    finally:
        signal.signal(signal.SIGTERM, previous)
