import math

import numpy as np

import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import fsolve

from components.gear_motor import GearMotor, default_parameters
from components.interfaces import FlowPort, RotationalLoadPort
from tests.physics.kim_load_flow import LoadFlowModel, with_end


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
        x = motor.step(x, 5e-3, FlowPort(q), FlowPort(-q), RotationalLoadPort(t_l))
    assert x[0] == pytest.approx(w_eq, rel=1e-6)
    assert x[1] - x[2] == pytest.approx(p_eq * 1e6, rel=1e-4)
    assert x[1] + x[2] == pytest.approx(p.initial_pressure_a + p.initial_pressure_b, rel=1e-12)


_LINEAR = (FlowPort(1e-4, -3e-11, 2e6, 1e-3, 2e-5), FlowPort(-1e-4, -2e-11, 1e6, -1e-3, 2e-5))
_ORIFICE = (FlowPort(k_s=3e-8, dks_dt=1e-6, p_s=7e6, k_t=-3e-8, dkt_dt=-1e-6, p_t=0.0, p_tr=5e3, orifice=1.0,
                     tau_lin=2e-5),
            FlowPort(k_s=-3e-8, dks_dt=-1e-6, p_s=7e6, k_t=3e-8, dkt_dt=1e-6, p_t=0.0, p_tr=5e3, orifice=1.0,
                     tau_lin=2e-5))
PORTS = [_LINEAR, _ORIFICE, (_ORIFICE[0], _LINEAR[1]), (_LINEAR[0], _ORIFICE[1])]


@pytest.mark.parametrize("qa, qb", PORTS, ids=["linear", "orifice", "orifice_linear", "linear_orifice"])
@pytest.mark.parametrize("w, pa, pb, tau", [(0.0, 3.5e6, 3.5e6, 0.0), (50.0, 4.5e6, 2.5e6, 1e-4),
                                            (-20.0, 3e6, 4e6, 3e-5), (150.0, 6.5e6, 0.5e6, 0.0)])
def test_chamber_equations_and_their_difference_eq_3(motor, qa, qb, w, pa, pb, tau):
    """Each chamber: V_t/(2 beta) p' = Q -+ (D_m w + leak); their difference is eq. (3) with V_t/(4 beta)."""
    p = default_parameters()
    load = RotationalLoadPort(4.0, 0.01, 2e-4, 40.0)
    dw, dpa, dpb = motor.derivative_function(qa, qb, load)(w, pa, pb, tau)
    p_l = pa - pb
    leak = (p.leakage_c0 + p.leakage_c1 * abs(w)) * p_l * (p_l ** 2 + p.leakage_reg_pressure ** 2) ** (
        (p.leakage_exponent - 1) / 2)
    friction = p.friction_b0 * w + p.friction_b1 * w * abs(w) + p.friction_b2 * w ** 3
    jt = p.rotor_inertia + load.inertia
    chamber = 2 * p.bulk_modulus / p.volume          # beta / (V_t/2)
    assert dw == pytest.approx((p.displacement * p_l - friction - load.torque_at(w)) / jt, rel=1e-12, abs=1e-9)
    assert dpa == pytest.approx(chamber * (qa.flow(pa, tau) - p.displacement * w - leak), rel=1e-12, abs=1e-3)
    assert dpb == pytest.approx(chamber * (qb.flow(pb, tau) + p.displacement * w + leak), rel=1e-12, abs=1e-3)
    q_l = 0.5 * (qa.flow(pa, tau) - qb.flow(pb, tau))
    assert dpa - dpb == pytest.approx(4 * p.bulk_modulus / p.volume * (q_l - p.displacement * w - leak),
                                      rel=1e-9, abs=1e-3)
    assert motor.rhs([w, pa, pb, 1.0], tau, qa, qb, load) == [dw, dpa, dpb, w]
    assert motor.pressure_rates([w, pa, pb, 1.0], tau, qa, qb, load) == (dpa, dpb)


@pytest.mark.parametrize("x_v", [0.0, 1e-4, 0.01, -0.02])
@pytest.mark.parametrize("w, p_l", [(0.0, 0.0), (60.0, 2e6), (-30.0, -5e5), (120.0, 6.9e6)])
def test_symmetric_ports_give_the_load_port_substeps(motor, x_v, w, p_l):
    """On p_A + p_B = P_s + P_T the stiffness bound is the one-chamber model's, written out here:
    4 beta/V_t (max(|dQ_L/dP_L|, C_vK_v |x_v| / sqrt(p_tr)) + dleak/dP_L) + |T_f' + b|/J + sqrt(4 beta D^2/(V_t J)):
    the same RK4 sub-steps, so the Kim runs do not move."""
    from components.servovalve import Servovalve, default_parameters as valve_defaults
    valve = Servovalve(valve_defaults())
    v, p = valve.params, default_parameters()
    qa, qb = valve.ports(x_v, 1.0, 3.5e6 + p_l / 2, 3.5e6 - p_l / 2)
    load = RotationalLoadPort(0.0, 0.02, 1e-4, w)
    _, dq_dp, _ = valve.flow(x_v, p_l)
    _, dleak = motor.leakage(w, p_l)
    kp, j = 4 * p.bulk_modulus / p.volume, p.rotor_inertia + load.inertia
    old = (kp * (max(abs(dq_dp), v.flow_gain * abs(x_v) / math.sqrt(v.transition_pressure)) + dleak)
           + abs(motor.friction_slope(w) + load.damping) / j + math.sqrt(kp * p.displacement ** 2 / j))
    lam = motor.stiffness_estimate([w, 3.5e6 + p_l / 2, 3.5e6 - p_l / 2, 0.0], qa, qb, load)
    assert lam == pytest.approx(old, rel=1e-13)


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
    x0 = [100.0, 6.75e6, 0.25e6, 0.0]
    qa, qb, load = FlowPort(2e-4, -4e-9, 6.75e6), FlowPort(-2e-4, -4e-9, 0.25e6), RotationalLoadPort(10.0)
    t = np.arange(101) * 5e-3
    ref = solve_ivp(lambda tau, y: motor.rhs(y, tau, qa, qb, load), (0.0, t[-1]), x0, method="Radau", t_eval=t,
                    rtol=1e-10, atol=[1e-8, 1e-2, 1e-2, 1e-10]).y
    x, got = x0, [x0]
    for _ in range(100):
        x = motor.step(x, 5e-3, qa, qb, load)
        got.append(x)
    got = np.array(got).T
    assert np.all(np.isfinite(got))
    for i in (0, 1, 2):                             # omega, p_A, p_B
        rng = np.ptp(ref[i])
        assert rng > 0 and np.max(np.abs(got[i] - ref[i])) < 5e-3 * rng, i


# --- the two-chamber servovalve + motor against the paper's one-state load-port model -----------------------
def _command(t):
    return 2.0 if t < 0.25 else -1.5          # the spool reverses at 0.25 s: both edge pairs are used


def _torque(t):
    return 5.0 if 0.1 <= t < 0.35 else 0.0


BREAKS = (0.1, 0.25, 0.35)
GRID = np.linspace(0.0, 0.6, 601)


@pytest.fixture(scope="module")
def paper_solution():
    return LoadFlowModel().simulate(GRID, _command, _torque, BREAKS)


def _ranges(ref):
    return [np.ptp(r) for r in ref]


def test_two_chamber_ode_is_the_papers_load_port_ode(paper_solution):
    """valve.flows + motor.rhs as one ODE (x_v, omega, p_A, p_B, theta), Radau at rtol 1e-10: x_v, omega,
    P_L = p_A - p_B and theta within 1e-6 of their range of eqs. (1)-(8) in the load-port form."""
    from components.servovalve import Servovalve, default_parameters as valve_defaults
    valve, motor = Servovalve(valve_defaults()), GearMotor(default_parameters())

    def rhs(t, y, u, t_l):
        f = valve.flows(y[0], y[2], y[3])
        d = motor.rhs(y[1:], 0.0, FlowPort(f.q_a, 0.0, y[2]), FlowPort(f.q_b, 0.0, y[3]), RotationalLoadPort(t_l))
        return [valve.spool_rate(y[0], u), *d]

    x = [0.0, *motor.initial_state()]
    got = np.full((5, GRID.size), np.nan)
    got[:, 0] = x
    pts = [0.0, *BREAKS, GRID[-1]]
    for a, b in zip(pts[:-1], pts[1:]):
        u, t_l = _command(0.5 * (a + b)), _torque(0.5 * (a + b))
        sel = np.nonzero((GRID > a) & (GRID <= b))[0]
        sol = solve_ivp(rhs, (a, b), x, method="Radau", rtol=1e-10, atol=[1e-12, 1e-9, 1e-3, 1e-3, 1e-9],
                        t_eval=with_end(GRID[sel], b), args=(u, t_l))
        assert sol.success
        got[:, sel] = sol.y[:, :sel.size]
        x = sol.y[:, -1]
    mine = [got[0], got[1], got[2] - got[3], got[4]]
    for name, a, b, rng in zip(("x_v", "omega", "P_L", "theta"), mine, paper_solution, _ranges(paper_solution)):
        assert rng > 0 and np.max(np.abs(a - b)) <= 1e-6 * rng, name
    # and the chambers stay on the symmetric case p_A + p_B = P_s + P_T
    assert np.max(np.abs(got[2] + got[3] - 7e6)) <= 1e-6 * np.ptp(got[2] - got[3])


#: the physics co-simulation (valve first at the Kim step 0.1 ms, motor in orifice form, load torque held
#: over a step) against the paper's ODE: max error / range of x_v, omega, P_L, theta (measured 2.7e-5, P_L)
COSIM_BOUND = 1e-4


def test_two_chamber_cosimulation_follows_the_papers_ode(paper_solution):
    from dataclasses import replace

    from components.servovalve import Servovalve, default_parameters as valve_defaults
    valve, motor = Servovalve(valve_defaults()), GearMotor(default_parameters())
    h = 1e-4
    x_v, x = 0.0, motor.initial_state()
    got = [[x_v, x[0], x[1] - x[2], x[3]]]
    n = int(round(GRID[-1] / h))
    every = int(round((GRID[1] - GRID[0]) / h))
    for i in range(n):
        t = i * h
        u = _command(t + 0.5 * h)
        x_v = valve.spool_step(x_v, u, h)                         # the valve steps first: ports at t + h
        qa, qb = (replace(q, tau_lin=h) for q in valve.ports(x_v, u, x[1], x[2]))
        x = motor.step(x, h, qa, qb, RotationalLoadPort(_torque(t + 0.5 * h)))
        if (i + 1) % every == 0:
            got.append([x_v, x[0], x[1] - x[2], x[3]])
    got = np.array(got).T
    errs = [np.max(np.abs(a - b)) / rng for a, b, rng in zip(got, paper_solution, _ranges(paper_solution))]
    assert max(errs) <= COSIM_BOUND, errs
