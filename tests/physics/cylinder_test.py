import numpy as np
import pytest
from scipy.integrate import solve_ivp

from components.cylinder import DoubleActingCylinder, default_parameters
from components.interfaces import FlowPort, TranslationalLoadPort
from components.loads import TranslationalLoad, translational_defaults
from components.parameters import ParameterError


@pytest.fixture
def cyl():
    return DoubleActingCylinder(default_parameters())


def load_port(y, v):
    return TranslationalLoad(translational_defaults()).port(y, v)


def test_static_force_balance(cyl):
    """Closed chambers, external pressures: settles where A (p_A - p_B) = k_load y."""
    x = np.array([4.0e6, 3.0e6, 0.0, 0.0])
    k_load = translational_defaults().stiffness
    a = default_parameters().area_a
    # hold the pressures with a stiff flow source (large negative slope around the set point)
    qa = FlowPort(0.0, -1e-6, 4.0e6)
    qb = FlowPort(0.0, -1e-6, 3.0e6)
    for _ in range(200):
        x = cyl.step(x, 1e-3, qa, qb, load_port(x[2], x[3]))
    assert x[2] == pytest.approx(a * (x[0] - x[1]) / k_load, rel=1e-6)
    assert cyl.actuator_force(x) == pytest.approx(k_load * x[2], rel=1e-6)


def test_hydraulic_stiffness_of_closed_chambers(cyl):
    """No flow, an external force: the piston settles at dF/(k_h + k_load), k_h = beta A^2 (1/V_A + 1/V_B)."""
    p = default_parameters()
    k_h = p.bulk_modulus * p.area_a ** 2 * (1 / p.dead_volume_a + 1 / p.dead_volume_b)
    x = cyl.initial_state()
    f_ext = 1000.0
    port = TranslationalLoadPort(f_ext, 0.0, 0.0, 0.0, 0.0, 0.0)
    for _ in range(400):
        x = cyl.step(x, 1e-3, FlowPort(), FlowPort(), port)
    # small-deflection stiffness; the volume change is second order
    assert -x[2] == pytest.approx(f_ext / k_h, rel=2e-3)


@pytest.mark.parametrize("h", [1e-5, 1e-4, 1e-3, 5e-3])
def test_step_matches_radau(cyl, h):
    """The exponential integrator against solve_ivp of the same right-hand side."""
    qa = FlowPort(2e-5, -2.7e-10, 3.5e6, 1e-4)
    qb = FlowPort(-2e-5, -2.7e-10, 3.5e6, -1e-4)
    port = TranslationalLoadPort(0.0, 6.45e6, 0.0, 0.0, 0.0, 0.0)
    x0 = cyl.initial_state()

    def f(t, y):
        return cyl.rhs(y, t, qa, qb, port)[0][:4]

    sol = solve_ivp(f, (0, h), x0, method="Radau", rtol=1e-11, atol=[1e-3, 1e-3, 1e-14, 1e-11])
    x = cyl.step(x0, h, qa, qb, port)
    scale = np.array([1e6, 1e6, 1e-3, 1e-2])
    assert np.max(np.abs(x - sol.y[:, -1]) / scale) < 1e-6


def test_jacobian_matches_finite_differences(cyl):
    qa = FlowPort(1e-5, -2.7e-10, 3.6e6, 2e-4)
    qb = FlowPort(-1e-5, -2.7e-10, 3.4e6, -2e-4)
    port = TranslationalLoadPort(50.0, 6.45e6, 10.0, 0.1, 1e-4, 0.0)
    x = np.array([3.7e6, 3.3e6, 2e-4, 1e-3])
    f0, j = cyl.rhs(x, 1e-5, qa, qb, port)
    steps = [10.0, 10.0, 1e-9, 1e-7]
    for k, d in enumerate(steps):
        xp, xm = x.copy(), x.copy()
        xp[k] += d
        xm[k] -= d
        num = (cyl.rhs(xp, 1e-5, qa, qb, port)[0] - cyl.rhs(xm, 1e-5, qa, qb, port)[0]) / (2 * d)
        assert np.allclose(j[:, k], num, rtol=1e-5, atol=1e-6 * np.max(np.abs(num)) + 1e-12)


def test_end_stop_holds_the_piston(cyl):
    p = default_parameters()
    x = cyl.initial_state()
    for _ in range(300):   # large flow into A, no load spring
        x = cyl.step(x, 1e-3, FlowPort(1e-4, -1e-11, 3.5e6), FlowPort(-1e-4, -1e-11, 3.5e6),
                         TranslationalLoadPort())
    assert np.isfinite(x).all()
    assert p.stroke < x[2] < p.stroke * 1.02   # pressed ~30 um into the stop by ~3e4 N


@pytest.mark.parametrize("change, message", [
    (dict(bulk_modulus=0.0), "bulk_modulus"),
    (dict(piston_mass=-1.0), "piston_mass"),
    (dict(dead_volume_a=1e-6), "dead_volume_a"),
    (dict(stroke=-1e-3), "stroke"),
    (dict(initial_position=5e-3), "initial_position"),
])
def test_bad_parameters_are_named(change, message):
    with pytest.raises(ParameterError, match=message):
        DoubleActingCylinder(default_parameters(**change))


# --- cavitation ------------------------------------------------------------------------------------------

def _expand_closed_chambers(cyl, v0=0.05, h=1e-4, n=400):
    """Closed chambers (no flow), the piston carried at ~v0 by a huge mass: chamber A expands."""
    x = np.array([*cyl.initial_state()[:2], 0.0, v0])
    heavy = TranslationalLoadPort(0.0, 0.0, 0.0, 1e12)
    xs = [x]
    for _ in range(n):
        x = cyl.step(x, h, FlowPort(), FlowPort(), heavy)
        xs.append(x)
    return np.array(xs)


def test_cavitation_floor_conserves_the_liquid_volume(cyl):
    """Closed chamber A grows with the piston. Liquid: p = p0 - beta ln(V/V0) (eq. 2.9 with Q = 0) until it
    reaches the vapour pressure at V1 = V0 exp((p0 - p_vap)/beta); from there the pressure stays at the floor
    and the cavity is exactly the volume swept since, V_cav = V - V1 (the volume balance)."""
    p = default_parameters()
    xs = _expand_closed_chambers(cyl)
    va = p.dead_volume_a + p.area_a * xs[:, 2]
    liquid = p.initial_pressure_a - p.bulk_modulus * np.log(va / p.dead_volume_a)
    before = liquid > p.vapour_pressure + p.cavitation_width
    assert before.sum() > 3 and (~before).sum() > 100
    assert np.allclose(xs[before, 0], liquid[before], rtol=1e-6)
    pa = np.array([cyl.pressures(x)[0] for x in xs])
    assert pa.min() >= p.vapour_pressure and pa[-1] == p.vapour_pressure
    v1 = p.dead_volume_a * np.exp((p.initial_pressure_a - p.vapour_pressure) / p.bulk_modulus)
    cav = np.array([cyl.cavity_volumes(x)[0] for x in xs])
    late = va > v1 * 1.05
    assert np.allclose(cav[late], va[late] - v1, rtol=2e-3), (cav[late][-1], va[late][-1] - v1)
    assert cav[0] == 0.0


def test_without_the_floor_the_pressure_falls_below_vacuum():
    off = DoubleActingCylinder(default_parameters(cavitation=0.0))
    xs = _expand_closed_chambers(off)
    pa = np.array([off.pressures(x)[0] for x in xs])
    assert pa.min() < -101325.0                                # below zero absolute: unphysical
    assert np.array_equal(pa, xs[:, 0])


def test_floor_blend_is_c1_and_invertible(cyl):
    p = default_parameters()
    for d in np.linspace(-3, 3, 61) * p.cavitation_width:
        q, s = cyl.chamber_pressure(p.vapour_pressure + d)
        q2, _ = cyl.chamber_pressure(p.vapour_pressure + d + 1.0)
        assert q >= p.vapour_pressure and 0.0 <= s <= 1.0
        assert (q2 - q) == pytest.approx(s, abs=2e-4)            # slope is the derivative
        if q > p.vapour_pressure:
            assert cyl.chamber_pressure(cyl.liquid_pressure(q))[0] == pytest.approx(q, rel=1e-12)
    assert cyl.chamber_pressure(3e6) == (3e6, 1.0)               # the operating range is untouched


def test_cavitation_jacobian_matches_finite_differences(cyl):
    p = default_parameters()
    x = np.array([p.vapour_pressure + 0.3 * p.cavitation_width, 4e6, 1e-3, 0.2])
    qa = FlowPort(0.0, 0.0, 0.0, 0.0, 0.0, k_s=1e-7, p_s=6.67e6, k_t=2e-7, p_t=0.0, p_tr=1e4, orifice=1.0)
    qb = FlowPort(1e-5, -1e-11, 4e6)
    lp = load_port(x[2], x[3])
    _, j = cyl.rhs(x, 0.0, qa, qb, lp)
    for k, dx in ((0, 10.0), (1, 10.0)):
        e = np.zeros(4)
        e[k] = dx
        fd = (cyl.rhs(x + e, 0.0, qa, qb, lp)[0] - cyl.rhs(x - e, 0.0, qa, qb, lp)[0]) / (2 * dx)
        assert np.allclose(j[:4, k], fd[:4], rtol=1e-5, atol=1e-6 * np.abs(fd).max()), k


def test_orifice_port_equals_the_valve_flows_at_any_pressure():
    """The valve's orifice form, evaluated by the receiver, equals eqs. (2.1)-(2.4) at chamber pressures far
    from where it was published (the linear form does not), and its slope is dQ/dp."""
    from components.pressure_valve import ProportionalPressureValve, default_parameters as valve_defaults

    valve = ProportionalPressureValve(valve_defaults())
    x_s, v_s = 5e-5, 1e-3
    qa, qb = valve.ports(x_s, v_s, 3.3e6, 3.3e6)
    for pa in (-9e4, 0.0, 1e5, 3.3e6, 6.6e6, 7e6):
        exact = valve.flows(x_s + v_s * 1e-4, pa, 3.3e6)
        assert qa.flow(pa, 1e-4) == pytest.approx(exact.q_a, rel=1e-9, abs=1e-15)
        assert qb.flow(3.3e6, 1e-4) == pytest.approx(exact.q_b, rel=1e-9, abs=1e-15)
        assert qa.slope(pa, 1e-4) == pytest.approx(exact.dq_a_dp_a, rel=1e-9)
    linear = FlowPort(qa.q, qa.dq_dp, qa.p_lin, qa.dq_dt)
    assert abs(linear.flow(0.0, 0.0) - valve.flows(x_s, 0.0, 3.3e6).q_a) > 0.05 * abs(qa.q)


@pytest.mark.parametrize("cavitation", [0.0, 1.0])
def test_float_kernel_agrees_with_the_plain_form(cavitation):
    """``step`` and ``pressure_rates`` (floats, one augmented matrix kept) against their plain forms on rhs's
    arrays (``step_plain``, ``pressure_rates_plain``): random states across the stroke and past the end stops,
    both port forms, cavitating chambers, loads with mass and ramps; agreement to 1e-12 of the state's scale."""
    rng = np.random.default_rng(23)
    cyl = DoubleActingCylinder(default_parameters(cavitation=cavitation))
    n = 0
    for i in range(200):
        x = cyl.initial_state() + np.array([rng.normal(0, 3e6), rng.normal(0, 3e6),
                                            rng.uniform(-1.05, 1.05) * cyl.stroke, rng.normal(0, 0.3)])
        x[:2] = np.maximum(x[:2], -5e5)

        def port(tau_lin):
            return FlowPort(rng.normal(0, 1e-4), -abs(rng.normal(0, 1e-11)), rng.normal(3e6, 1e6),
                            rng.normal(0, 1e-2), tau_lin, k_s=rng.normal(1e-7, 1e-7), dks_dt=rng.normal(0, 1e-4),
                            p_s=2.1e7, k_t=rng.normal(1e-7, 1e-7), dkt_dt=rng.normal(0, 1e-4), p_t=0.0,
                            p_tr=rng.uniform(1e4, 1e5), orifice=float(i % 2))

        qa, qb = port(rng.uniform(0, 1e-4)), port(0.0)
        load = TranslationalLoadPort(rng.normal(0, 1e3), abs(rng.normal(0, 1e5)), abs(rng.normal(0, 1e3)),
                                     abs(rng.normal(0, 10)), x[2], x[3], rng.normal(0, 1e4), rng.uniform(0, 1e-4))
        h = float(rng.choice([1e-4, 3e-4, 1e-3]))
        plain = cyl.step_plain(x, h, qa, qb, load)
        if not np.all(np.isfinite(plain)):
            continue
        scale = np.maximum(np.abs(plain), [1.0, 1.0, 1e-6, 1e-6])
        assert np.all(np.abs(cyl.step(x, h, qa, qb, load) - plain) <= 1e-12 * scale)
        rates = np.array(cyl.pressure_rates_plain(plain, h, qa, qb, load))
        assert np.all(np.abs(np.array(cyl.pressure_rates(plain, h, qa, qb, load)) - rates)
                      <= 1e-12 * np.maximum(np.abs(rates), 1.0))
        n += 1
    assert n > 150
