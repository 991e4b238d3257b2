import numpy as np
import pytest

from components.gear_motor import GearMotor
from components.gear_motor import default_parameters as motor_defaults
from components.kim_controller import (StateFeedback, default_parameters, gains_closed_form, itae_poles,
                                       sampled_characteristic, triple_integrator)
from components.parameters import ParameterError
from components.servovalve import Servovalve
from components.servovalve import default_parameters as valve_defaults


@pytest.fixture(params=[0, 1, 2])
def ctrl(request):
    return StateFeedback(default_parameters(mode=float(request.param)))


def test_itae_roots_are_the_papers():
    roots = sorted(itae_poles(3, 1.0), key=lambda z: z.imag)
    assert roots[0].real == pytest.approx(-0.521, abs=1e-3) and roots[0].imag == pytest.approx(-1.068, abs=1e-3)
    assert roots[1].real == pytest.approx(-0.7081, abs=1e-3)


def test_closed_loop_and_estimator_poles(ctrl):
    h = ctrl.params.sample_time
    if ctrl.mode == 2:
        a = np.zeros((4, 4))
        a[:3, :3], a[3, :3], a[3, 3] = ctrl.phi, -h * ctrl.hvec, 1.0
        b = np.append(ctrl.gamma, 0.0)
        got = np.linalg.eigvals(a - np.outer(b, np.append(ctrl.K, ctrl.k_int)))
        want = np.exp(itae_poles(4, ctrl.params.omega_c) * h)
    else:
        got = np.linalg.eigvals(ctrl.phi - np.outer(ctrl.gamma, ctrl.K))
        want = np.exp(itae_poles(3, ctrl.params.omega_c) * h)
    assert np.allclose(np.sort_complex(got), np.sort_complex(want), atol=1e-9)
    est = np.linalg.eigvals(ctrl.phi - np.outer(ctrl.L, ctrl.hvec))
    assert np.allclose(np.sort_complex(est), np.sort_complex(np.exp(itae_poles(3, ctrl.params.omega_e) * h)),
                       atol=1e-9)


def test_sampled_characteristic_is_eq_38():
    w, h = 50.0, 5e-3
    p = np.real(np.poly(np.exp(itae_poles(3, w) * h)))
    # the paper rounds the roots to 4 digits; the fixed closed forms agree to that precision
    assert np.allclose(sampled_characteristic(w, h), p[1:], rtol=0, atol=2e-4)


def test_closed_forms_agree_with_pole_placement():
    c = StateFeedback(default_parameters())
    k, l_gain = gains_closed_form(c.params.omega_c, c.params.omega_e, c.params.sample_time)
    assert np.allclose(k, c.K, rtol=5e-4)
    assert np.allclose(l_gain, c.L, rtol=5e-4)


def test_unit_dc_gain_and_eq_49():
    """Step the sampled Brunovsky loop z+ = Phi z + Gamma (N r - K z) from rest: z1 settles at r (unit DC
    gain, by simulation); at rest z2 = z3 = v = 0, so N r = k1 z1, i.e. eq. (49) is N = k1."""
    c = StateFeedback(default_parameters())
    phi, gamma, hv = triple_integrator(c.params.sample_time)
    z, r = np.zeros(3), 50.0
    for _ in range(2000):                           # 10 s at 5 ms, the ITAE poles at 50 rad/s settle in 0.2 s
        z = phi @ z + gamma * (c.N * r - float(np.dot(c.K, z)))
    assert float(hv @ z) == pytest.approx(r, rel=1e-9)
    assert c.N == pytest.approx(c.K[0])


@pytest.mark.parametrize("x", [(20.0, 5e5, 0.01), (150.0, 3.8e6, 0.11), (5.0, 2e4, 0.002), (60.0, 6.2e6, 0.05)])
@pytest.mark.parametrize("t_l", [0.0, 5.0])
def test_linearising_transform_against_finite_differences(x, t_l):
    """v = dz3/dt along the plant: a(x) + b(x) u from the chain rule vs a numerical derivative of z3."""
    c = StateFeedback(default_parameters())
    motor, valve = GearMotor(motor_defaults()), Servovalve(valve_defaults())
    u = 1.7

    def f(state):
        w, p, xv = state
        q, _, _ = valve.flow(xv, p)
        leak, _ = motor.leakage(w, p)
        return np.array([(motor.dm * p - motor.friction(w) - t_l) / motor.jm,
                         motor.kp * (q - motor.dm * w - leak), valve.spool_rate(xv, u)])

    def z3(state):
        return c.plant_terms(*state, t_l)["z3"]

    xs = np.array(x)
    dt = 1e-7
    num = (z3(xs + dt * f(xs)) - z3(xs - dt * f(xs))) / (2 * dt)
    terms = c.plant_terms(*xs, t_l)
    assert terms["a"] + terms["b"] * u == pytest.approx(num, rel=1e-5)
    assert terms["z2"] == pytest.approx(f(xs)[0])


@pytest.mark.parametrize("x", [(20.0, 5e5, 0.01), (150.0, 3.8e6, 0.11), (40.0, -3e5, -0.004)])
def test_inverse_transform(x):
    c = StateFeedback(default_parameters())
    t_l = 5.0
    terms = c.plant_terms(*x, t_l)
    back = c.invert(np.array([x[0], terms["z2"], terms["z3"]]), t_l)
    assert np.allclose(back, x, rtol=1e-8)


def test_bad_mode_is_refused():
    with pytest.raises(ParameterError, match="mode"):
        StateFeedback(default_parameters(mode=1.5))


def test_itae_prototype_by_partial_fractions_equals_python_control():
    """scenarios.papers.kim_hooks.itae_response (numpy partial fractions, no python-control import in
    workers) against control.step_response of eq. (37)."""
    import control

    from scenarios.papers.kim_hooks import itae_response

    t = np.linspace(0.0, 0.4, 401)
    for omega in (5.0, 50.0):
        g = control.tf([omega ** 3], [1.0, 1.75 * omega, 2.15 * omega ** 2, omega ** 3])
        _, y = control.step_response(g, T=t)
        assert np.max(np.abs(itae_response(t, 30.0, omega) - 30.0 * np.asarray(y))) < 1e-9
