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
