import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from components.pressure_valve import (ProportionalPressureValve, default_parameters, load_flow_closed_form,
                                       null_gains)


@pytest.fixture
def valve():
    return ProportionalPressureValve(default_parameters())


@pytest.mark.parametrize("x_s", [-1.5e-4, -2e-5, 0.0, 4e-5, 1.9e-4])
@pytest.mark.parametrize("p_l", [-3e6, 0.0, 1.5e6, 5e6])
def test_reduced_form_is_eq_2_8(valve, x_s, p_l):
    params = default_parameters()
    expected = load_flow_closed_form(params, x_s, p_l)
    assert valve.load_flow(x_s, p_l) == pytest.approx(expected, rel=1e-4, abs=1e-12)   # laminar-transition regularisation


def test_null_gains_are_merritt(valve):
    """K_q0 and K_c0 (Cho 2.16-2.17) against central differences of the valve's own load flow."""
    kq0, kc0 = null_gains(default_parameters())
    dx, dp = 1e-9, 1e2
    kq = (valve.load_flow(dx, 0.0) - valve.load_flow(-dx, 0.0)) / (2 * dx)
    kc = -(valve.load_flow(0.0, dp) - valve.load_flow(0.0, -dp)) / (2 * dp)
    assert kq == pytest.approx(kq0, rel=1e-5)
    assert kc == pytest.approx(kc0, rel=1e-5)


def test_flow_slopes_are_derivatives(valve):
    x, pa, pb = 3e-5, 4.1e6, 2.2e6
    f = valve.flows(x, pa, pb)
    h = 10.0
    assert f.dq_a_dp_a == pytest.approx((valve.flows(x, pa + h, pb).q_a - valve.flows(x, pa - h, pb).q_a) / (2 * h),
                                        rel=1e-6)
    assert f.dq_b_dp_b == pytest.approx((valve.flows(x, pa, pb + h).q_b - valve.flows(x, pa, pb - h).q_b) / (2 * h),
                                        rel=1e-6)
    hx = 1e-10
    assert f.dq_a_dx == pytest.approx((valve.flows(x + hx, pa, pb).q_a - valve.flows(x - hx, pa, pb).q_a) / (2 * hx),
                                      rel=1e-5)


def test_openings_clip_at_zero(valve):
    """Beyond the underlap one metering edge is closed: no flow from A to tank."""
    u, ps = default_parameters().underlap, default_parameters().supply_pressure
    f = valve.flows(2 * u, 0.0, ps)        # A at tank pressure: only supply -> A can flow
    q1 = valve.k_orifice * (3 * u) * math.sqrt(ps)
    assert f.q_a == pytest.approx(q1, rel=1e-3)


def test_null_equilibrium_is_half_supply(valve):
    ps = default_parameters().supply_pressure
    f = valve.flows(0.0, ps / 2, ps / 2)
    assert f.q_a == pytest.approx(0.0, abs=1e-15) and f.q_b == pytest.approx(0.0, abs=1e-15)


@pytest.mark.parametrize("h", [1e-6, 1e-4, 5e-3])
def test_exact_spool_step_matches_ode(valve, h):
    v_i, pa, pb = 5.0, 3.9e6, 3.1e6
    x = (1e-5, 0.0)
    sol = solve_ivp(lambda t, y: valve.spool_rhs(y, v_i, pa, pb), (0, h), x, method="Radau", rtol=1e-11,
                    atol=[1e-16, 1e-12])
    xs, vs = valve.spool_step(x, v_i, pa, pb, h)
    assert xs == pytest.approx(sol.y[0, -1], rel=1e-7, abs=1e-15)
    assert vs == pytest.approx(sol.y[1, -1], rel=1e-5, abs=1e-10)


def test_spool_step_converges_to_static_position(valve):
    x = (0.0, 0.0)
    for _ in range(2000):      # slow spool pole -k_s/b_s = -3.7 1/s
        x = valve.spool_step(x, 5.0, 3.9e6, 3.1e6, 5e-3)
    assert x[0] == pytest.approx(valve.spool_equilibrium(5.0, 3.9e6, 3.1e6), rel=1e-9)
    assert np.isfinite(x).all()


@pytest.mark.parametrize("h", [1e-5, 1e-4, 1e-3])
def test_spool_step_with_pressure_rates_equals_an_ode_with_ramped_pressures(h):
    """The spool integrated with the chamber pressures extrapolated by their rates, p + dp/dt tau (the
    cylinder's second-order coupling), against Radau of eq. (2.12) with those ramps: exact for a linear
    spool, so to 1e-7 of the motion; without the rates the same step misses by far more."""
    import numpy as np
    from scipy.integrate import solve_ivp
    v = ProportionalPressureValve(default_parameters())
    x0, vi, pa, pb, dpa, dpb = (1e-5, 2e-3), 4.0, 3.8e6, 3.2e6, 2.0e8, -1.5e8

    def rhs(t, x):
        return v.spool_rhs(x, vi, pa + dpa * t, pb + dpb * t)
    ref = solve_ivp(rhs, (0.0, h), x0, method="Radau", rtol=1e-12, atol=[1e-15, 1e-12]).y[:, -1]
    got = np.array(v.spool_step(x0, vi, pa, pb, h, dpa, dpb))
    held = np.array(v.spool_step(x0, vi, pa, pb, h))
    scale = abs(ref[0] - x0[0])
    assert scale > 0 and abs(got[0] - ref[0]) < 1e-7 * scale + 1e-16
    assert abs(held[0] - ref[0]) > 1e3 * abs(got[0] - ref[0])


def test_valves_of_one_spool_share_their_discretisations_and_no_other():
    """The discretisation depends on the spool's mass, damping and spring and the step: a valve built anew (each
    run of a study builds its own) finds the ones made before it; a valve with another spring makes its own,
    which is the exact discretisation of its own spool (against scipy's expm of its matrix)."""
    import numpy as np
    from scipy.linalg import expm

    from components.pressure_valve import ProportionalPressureValve, default_parameters

    h = 1.2345e-4
    first = ProportionalPressureValve(default_parameters())
    made = first._discretisation(h)
    again = ProportionalPressureValve(default_parameters())
    assert again.has_discretisation(h) and again._discretisation(h) is made
    stiffer = ProportionalPressureValve(default_parameters(spring_stiffness=2 * first.k_s))
    assert not stiffer.has_discretisation(h)
    phi, gamma0, _ = stiffer._discretisation(h)
    a, b = stiffer.spool_matrices()
    m = np.zeros((3, 3))
    m[:2, :2], m[:2, 2] = a * h, b * h
    e = expm(m)
    assert np.allclose(phi, e[:2, :2].ravel(), rtol=1e-13, atol=0) and np.allclose(gamma0, e[:2, 2], rtol=1e-12)
    assert phi != made[0]


def test_the_shared_discretisations_keep_the_latest_spools_only():
    """A study that varies a spool parameter builds a new spool per run: the process keeps the discretisations
    of the 16 latest, not of every one (a valve still holding its own after they are dropped)."""
    from components import pressure_valve as pv

    first = pv.ProportionalPressureValve(pv.default_parameters(spool_damping=1.0))
    made = first._discretisation(1e-4)
    for k in range(40):
        pv.ProportionalPressureValve(pv.default_parameters(spool_damping=2.0 + k))._discretisation(1e-4)
    assert len(pv._DISCRETISATIONS) <= pv._SPOOLS_KEPT
    assert (first.m_s, first.b_s, first.k_s) not in pv._DISCRETISATIONS
    assert first._discretisation(1e-4) is made
