"""Both loads against hand-computed closed forms (the monolithic reference uses the same classes, so it
cannot catch a wrong load)."""
from __future__ import annotations

import pytest

from components.loads import RotationalLoad, TranslationalLoad, rotational_defaults, translational_defaults
from components.parameters import ParameterError


def rot(**over):
    base = dict(inertia=0.01, damping=0.2, base_torque=1.0, step_torque=6.0, step_on=1.0, step_off=1.5)
    base.update(over)
    return RotationalLoad(rotational_defaults(**base))


@pytest.mark.parametrize("t, expected", [(0.0, 1.0), (0.999, 1.0), (1.0, 6.0), (1.2, 6.0), (1.4999, 6.0),
                                         (1.5, 1.0), (3.0, 1.0)])
def test_rotational_step_window_is_closed_open(t, expected):
    """T_profile = T_step on [t_on, t_off), T_base elsewhere."""
    assert rot().profile(t) == expected


def test_rotational_torque_adds_profile_external_and_damping():
    """T_L = T_profile + T_ext + b omega: 6 + 0.5 + 0.2 * 30 = 12.5 N.m inside the window."""
    assert rot().torque(1.2, 30.0, 0.5) == pytest.approx(12.5, rel=1e-15)
    assert rot().torque(0.2, -10.0) == pytest.approx(1.0 - 2.0, rel=1e-15)


def test_rotational_port_reports_its_impedance():
    port = rot().port(1.2, 30.0)
    assert (port.torque, port.damping, port.inertia, port.omega_lin) == pytest.approx((12.0, 0.2, 0.01, 30.0))


def test_rotational_window_must_not_end_before_it_starts():
    with pytest.raises(ParameterError, match="step_off"):
        rot(step_on=2.0, step_off=1.0)


def trans(**over):
    base = dict(stiffness=6.45e6, damping=100.0, mass=2.0, spring_origin=1e-3)
    base.update(over)
    return TranslationalLoad(translational_defaults(**base))


def test_translational_spring_is_relaxed_at_its_origin():
    """F = k (y - y0) + b v + F_ext: zero at y = y0, v = 0; 6.45e6 * 1e-4 = 645 N at 0.1 mm past it."""
    load = trans()
    assert load.force(1e-3, 0.0) == 0.0
    assert load.force(1.1e-3, 0.0) == pytest.approx(645.0, rel=1e-12)
    assert load.force(0.9e-3, 0.02, 5.0) == pytest.approx(-645.0 + 2.0 + 5.0, rel=1e-12)


def test_translational_port_reports_its_impedance():
    port = trans().port(1.1e-3, 0.02)
    assert port.force == pytest.approx(645.0 + 2.0, rel=1e-12)
    assert (port.stiffness, port.damping, port.mass) == (6.45e6, 100.0, 2.0)


def test_translational_port_evaluated_ahead_ramps_the_external_force():
    """port(..., ahead=h): F = k (y - y0) + b v + F_ext + dF_ext/dt h (k = 1e4 N/m, b = 100 N.s/m, y = 2 mm,
    v = 0.1 m/s, F_ext = -3000 N ramping at -1e7 N/s, h = 1e-4 s: 20 + 10 - 3000 - 1000 = -3970 N); read with
    its time offset tau_lin = h the receiver sees at every tau the force of the port taken at the step start."""
    from components.interfaces import TranslationalLoadPort

    load = TranslationalLoad(translational_defaults(stiffness=1e4, damping=100.0, mass=0.0, spring_origin=0.0))
    now = load.port(2e-3, 0.1, -3000.0, -1e7)
    ahead = load.port(2e-3, 0.1, -3000.0, -1e7, ahead=1e-4)
    assert ahead.force == pytest.approx(-3970.0, rel=1e-12) and ahead.dforce_dt == -1e7
    later = TranslationalLoadPort(ahead.force, ahead.stiffness, ahead.damping, ahead.mass, ahead.y_lin,
                                  ahead.v_lin, ahead.dforce_dt, tau_lin=1e-4)
    for tau in (0.0, 3e-5, 1e-4):
        assert later.force_at(2.5e-3, 0.2, tau) == pytest.approx(now.force_at(2.5e-3, 0.2, tau), rel=1e-12)
        assert now.force_at(2.5e-3, 0.2, tau) == pytest.approx(25.0 + 20.0 - 3000.0 - 1e7 * tau, rel=1e-12)
