import numpy as np
import pytest

import fem
from fem import steady
from lowrank.eigs import rightmost_eigenvalues


def test_newton_steady_state_solves_the_equations(model, states):
    assert states.newton_updates[-1] < 1e-12
    F, div = steady.residual(model, states.v_inf, states.p_inf)
    F_stokes, _ = steady.residual(model, states.stokes, states.p_inf)
    assert np.linalg.norm(F) < 1e-10 * np.linalg.norm(F_stokes)
    assert np.linalg.norm(div) < 1e-12
    # Quadratic convergence at the end.
    u = states.newton_updates
    assert u[-1] < u[-2] ** 1.5


def test_picard_iterates_approach_newton(states):
    assert states.iterates.shape[0] == 11
    assert np.array_equal(states.picard(0), states.stokes)
    err = states.rel_err
    assert np.all(np.diff(err) < 0)
    assert 0.05 < err[3] < 0.2  # the paper's 0.094 (another mesh)
    assert err[10] < 0.01
    with pytest.raises(ValueError, match="not computed"):
        states.picard(11)


def test_steady_states_are_cached(model, states):
    again = model.steady_states(picard_steps=10)
    assert np.array_equal(again.v_inf, states.v_inf)
    assert np.array_equal(again.iterates, states.iterates)
    with pytest.raises(ValueError, match="picard_steps"):
        model.steady_states(picard_steps=-1)


def test_newton_failure_carries_history(model, states):
    v, p = steady.stokes(model)
    with pytest.raises(steady.NewtonError) as info:
        steady.newton(model, v, p, maxiter=2)
    err = info.value
    assert len(err.residuals) == 2 and len(err.updates) == 2
    assert err.v.shape == (model.n_v,)
    assert np.all(np.isfinite(err.residuals))


def test_dfg_2d1_drag_at_level_0(model):
    dfg = fem.cylinder_wake(0, fem.FlowParameters(U_max=0.3))
    s = dfg.steady_states(picard_steps=3)
    f = dfg.forces(s.v_inf, s.p_inf)
    # Reference values: Schaefer & Turek 1996 / John & Matthies 2001.
    assert f.c_D == pytest.approx(5.57953523384, rel=5e-3)
    assert f.delta_p == pytest.approx(0.11752016697, rel=1e-2)
    assert abs(f.c_L) < 0.02


def test_sensor_outputs_of_the_steady_wake(model, states):
    y = model.outputs(states.v_inf)
    # The middle strip sits in the velocity deficit behind the cylinder.
    assert 0 < y[1] < min(y[0], y[2]) < max(y[0], y[2]) < 1
    # Nearly symmetric (the cylinder is 0.005 below the channel axis).
    assert y[0] == pytest.approx(y[2], rel=0.1)
    assert abs(y[3] + y[5]) < 0.2 * (abs(y[3]) + abs(y[5]))


def test_wake_is_unstable_at_re_100(model, states):
    pencil = model.linearize(states.v_inf).pencil()
    result = rightmost_eigenvalues(pencil, k=2, shifts=(0.5 + 11j,))
    top = result.eigenvalues[0]
    assert top.real > 0 and abs(top.imag) > 5
    assert result.residuals[0] < 1e-8
    # The stable Stokes linearization has no eigenvalue there.
    stokes = model.linearize(np.zeros(model.n_v)).pencil()
    assert rightmost_eigenvalues(stokes, k=2, shifts=(0.5,)).eigenvalues.real.max() < 0


@pytest.mark.slow
def test_dfg_2d1_at_the_default_level():
    dfg = fem.cylinder_wake(fem.DEFAULT_LEVEL, fem.FlowParameters(U_max=0.3))
    assert 19000 < dfg.n_v < 20000  # the paper's 19,500
    s = dfg.steady_states(picard_steps=3)
    f = dfg.forces(s.v_inf, s.p_inf)
    assert f.c_D == pytest.approx(5.57953523384, rel=5e-3)
    assert f.delta_p == pytest.approx(0.11752016697, rel=1e-2)
    assert f.c_L == pytest.approx(0.010618948146, rel=5e-2)


@pytest.mark.slow
def test_picard_errors_at_the_default_level_follow_the_paper():
    model = fem.cylinder_wake(fem.DEFAULT_LEVEL)
    states = model.steady_states(picard_steps=10)
    paper = {3: 0.094, 5: 0.030, 6: 0.018, 7: 0.011, 8: 0.006, 10: 0.002}
    for step, value in paper.items():
        # Same trend and magnitude on another mesh (references.md): within 25 %.
        assert states.rel_err[step] == pytest.approx(value, rel=0.25)


@pytest.mark.parametrize("maxiter", [0, -1, 2.5, True])
def test_newton_steps_must_be_a_positive_integer(model, states, maxiter):
    message = r"maxiter \(Newton steps\) must be a positive integer"
    with pytest.raises(ValueError, match=message):
        steady.newton(model, states.v_inf, states.p_inf, maxiter=maxiter)
    with pytest.raises(ValueError, match=message):  # before the cached states are read
        model.steady_states(picard_steps=10, maxiter=maxiter)
