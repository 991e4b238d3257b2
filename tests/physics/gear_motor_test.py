import math

import pytest
from scipy.optimize import fsolve

from components.gear_motor import GearMotor, default_parameters
from components.interfaces import FlowPort, RotationalLoadPort


@pytest.fixture
def motor():
    return GearMotor(default_parameters())


@pytest.mark.parametrize("q, t_l", [(5e-5, 0.0), (1e-4, 5.0), (2.9e-4, 10.0)])
def test_steady_speed_is_torque_and_flow_balance(motor, q, t_l):
    """Constant supply flow: the motor settles where D_m P = T_f(w) + T_L and Q = D_m w + leak(w, P)."""
    p = default_parameters()

    def balance(z):
        w, pl = z[0], z[1] * 1e6
        # the documented regularisation p (p^2 + p_r^2)^((n-1)/2) of P^n
        leak = (p.leakage_c0 + p.leakage_c1 * w) * pl * (pl * pl + p.leakage_reg_pressure ** 2) ** (
            (p.leakage_exponent - 1) / 2)
        tf = p.friction_b0 * w + p.friction_b1 * w * w + p.friction_b2 * w ** 3
        return [p.displacement * pl - tf - t_l, (q - p.displacement * w - leak) * 1e4]

    w_eq, p_eq = fsolve(balance, [q / p.displacement, 1.0])
    x = motor.initial_state()
    for _ in range(400):
        x = motor.step(x, 5e-3, FlowPort(q), RotationalLoadPort(t_l))
    assert x[0] == pytest.approx(w_eq, rel=1e-6)
    assert x[1] == pytest.approx(p_eq * 1e6, rel=1e-4)


def test_fast_derivative_agrees_with_the_loss_functions(motor):
    q = FlowPort(1e-4, -3e-11, 2e6, 1e-3)
    load = RotationalLoadPort(4.0, 0.01, 2e-4, 40.0)
    for w, p, tau in [(0.0, 0.0, 0.0), (50.0, 2e6, 1e-4), (-20.0, -1e6, 3e-5), (150.0, 6e6, 0.0)]:
        dw, dp = motor.derivative_function(q, load)(w, p, tau)
        leak, _ = motor.leakage(w, p)
        jt = motor.jm + load.inertia
        assert dw == pytest.approx((motor.dm * p - motor.friction(w) - load.torque_at(w)) / jt, rel=1e-12, abs=1e-9)
        assert dp == pytest.approx(motor.kp * (q.flow(p, tau) - motor.dm * w - leak), rel=1e-12, abs=1e-3)


def test_friction_slopes(motor):
    for w in (-80.0, 3.0, 120.0):
        h = 1e-4
        assert motor.friction_slope(w) == pytest.approx((motor.friction(w + h) - motor.friction(w - h)) / (2 * h),
                                                        rel=1e-6)
        assert motor.friction_curvature(w) == pytest.approx(
            (motor.friction_slope(w + h) - motor.friction_slope(w - h)) / (2 * h), rel=1e-5)


def test_large_steps_stay_stable(motor):
    """Sub-steps follow the local stiffness, so 5 ms steps near P_s follow the transient: every 5 ms state
    within 0.5 % of the range of a Radau solution of the same equations (the valve port held)."""
    import numpy as np
    from scipy.integrate import solve_ivp
    x0 = [100.0, 6.5e6, 0.0]
    q, load = FlowPort(2e-4, -2e-9, 6.5e6), RotationalLoadPort(10.0)
    t = np.arange(101) * 5e-3
    ref = solve_ivp(lambda tau, y: motor.rhs(y, tau, q, load), (0.0, t[-1]), x0, method="Radau", t_eval=t,
                    rtol=1e-10, atol=[1e-8, 1e-2, 1e-10]).y
    x, got = x0, [x0]
    for _ in range(100):
        x = motor.step(x, 5e-3, q, load)
        got.append(x)
    got = np.array(got).T
    assert np.all(np.isfinite(got))
    for i in (0, 1):                                # omega, P_L
        rng = np.ptp(ref[i])
        assert rng > 0 and np.max(np.abs(got[i] - ref[i])) < 5e-3 * rng, i
