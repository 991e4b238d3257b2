import math

import pytest

from components.interfaces import FlowPort
from components.servovalve import Servovalve, default_parameters


@pytest.fixture
def sv():
    return Servovalve(default_parameters())


@pytest.mark.parametrize("h", [1e-5, 1e-4, 5e-3, 0.3])
def test_spool_step_is_first_order_solution(sv, h):
    p = default_parameters()
    x = 0.0
    t = 0.0
    for _ in range(5):
        x = sv.spool_step(x, 2.0, h)
        t += h
    assert x == pytest.approx(p.current_gain * 2.0 * (1 - math.exp(-t / p.time_constant)), rel=1e-12)


def test_flow_is_paper_eq_2_for_positive_spool(sv):
    p = default_parameters()
    q, _, _ = sv.flow(0.02, 2e6)
    assert q == pytest.approx(p.flow_gain * 0.02 * math.sqrt(p.supply_pressure - 2e6), rel=1e-6)


def test_negative_spool_uses_the_other_edge(sv):
    p = default_parameters()
    q, _, _ = sv.flow(-0.02, 2e6)
    assert q == pytest.approx(-p.flow_gain * 0.02 * math.sqrt(p.supply_pressure + 2e6), rel=1e-6)


@pytest.mark.parametrize("p_l", [7e6, 7.0001e6, 9e6, -9e6])
def test_no_nan_at_or_above_supply(sv, p_l):
    q, dq, dx = sv.flow(0.03, p_l)
    assert all(math.isfinite(v) for v in (q, dq, dx))
    if p_l > 7.1e6:
        assert q < 0          # flow reverses into the supply


def test_slope_is_derivative(sv):
    x, p = 0.015, 3e6
    h = 5.0
    num = (sv.flow(x, p + h)[0] - sv.flow(x, p - h)[0]) / (2 * h)
    assert sv.flow(x, p)[1] == pytest.approx(num, rel=1e-6)


# --- work ports A and B ------------------------------------------------------------------------------------
def _g(dp, p_tr):
    """The orifice law written out: dp (dp^2 + p_tr^2)^(-1/4)."""
    return dp / (dp * dp + p_tr * p_tr) ** 0.25


@pytest.fixture(params=[0.0, 5e5], ids=["tank0", "tank5bar"])
def valve(request):
    return Servovalve(default_parameters(tank_pressure=request.param))


@pytest.mark.parametrize("x_v", [0.02, 3e-4, -3e-4, -0.02])
@pytest.mark.parametrize("p_a, p_b", [(3.5e6, 3.5e6), (5e6, 1e6), (1e6, 6.9e6), (7.2e6, -2e5), (0.0, 0.0)])
def test_port_flows_are_the_orifice_law_of_each_open_edge(valve, x_v, p_a, p_b):
    """x_v > 0: supply -> A and B -> tank; x_v < 0: supply -> B and A -> tank; k_e = sqrt(2) C_vK_v |x_v|,
    edge transition pressure p_tr/2."""
    p = valve.params
    k, ptr = math.sqrt(2.0) * p.flow_gain * abs(x_v), p.transition_pressure / 2
    if x_v > 0:
        qa, qb = k * _g(p.supply_pressure - p_a, ptr), -k * _g(p_b - p.tank_pressure, ptr)
    else:
        qa, qb = -k * _g(p_a - p.tank_pressure, ptr), k * _g(p.supply_pressure - p_b, ptr)
    f = valve.flows(x_v, p_a, p_b)
    assert f.q_a == pytest.approx(qa, rel=1e-12, abs=1e-20)
    assert f.q_b == pytest.approx(qb, rel=1e-12, abs=1e-20)
    # the ports at these pressures carry the same flows and slopes; their rates follow the spool rate
    u = 1.0
    for port, q, s, dx, p_lin in zip(valve.ports(x_v, u, p_a, p_b), (f.q_a, f.q_b), (f.dq_a_dp_a, f.dq_b_dp_b),
                                     (f.dq_a_dx, f.dq_b_dx), (p_a, p_b)):
        assert (port.q, port.dq_dp, port.p_lin) == (pytest.approx(q, rel=1e-15, abs=1e-30),
                                                    pytest.approx(s, rel=1e-15, abs=1e-40), p_lin)
        assert port.dq_dt == pytest.approx(dx * valve.spool_rate(x_v, u), rel=1e-15, abs=1e-40)
    # the orifice form a receiver integrates gives the same flows at any of its pressures
    port_a, port_b = valve.ports(x_v, 1.0, 3.5e6, 3.5e6)
    assert port_a.flow(p_a, 0.0) == pytest.approx(qa, rel=1e-12, abs=1e-20)
    assert port_b.flow(p_b, 0.0) == pytest.approx(qb, rel=1e-12, abs=1e-20)


@pytest.mark.parametrize("x_v", [-0.03, -0.01, -1e-4, 0.0, 1e-4, 0.01, 0.03])
@pytest.mark.parametrize("p_l", [-9e6, -6.5e6, -2e6, -1e4, 0.0, 1e4, 3e6, 6.99e6, 7e6, 7.01e6, 9e6])
def test_load_flow_of_the_symmetric_ports_is_eq_2(valve, x_v, p_l):
    """With p_A + p_B = P_s + P_T, (Q_A - Q_B)/2 is eq. (2) as written in the paper's form (and Q_A = -Q_B)."""
    p = valve.params
    mean = (p.supply_pressure + p.tank_pressure) / 2
    f = valve.flows(x_v, mean + p_l / 2, mean - p_l / 2)
    sgn = 1.0 if x_v >= 0 else -1.0
    eq2 = p.flow_gain * x_v * _g(p.supply_pressure - p.tank_pressure - sgn * p_l, p.transition_pressure)
    scale = p.flow_gain * 0.03 * 4e3
    assert 0.5 * (f.q_a - f.q_b) == pytest.approx(eq2, rel=1e-12, abs=1e-12 * scale)
    assert 0.5 * (f.q_a - f.q_b) == pytest.approx(valve.flow(x_v, p_l)[0], rel=1e-12, abs=1e-12 * scale)
    assert abs(f.q_a + f.q_b) <= 1e-12 * scale
    # slopes: a chamber of V_t/2 sees twice the load-port slope
    _, dq_dp, dq_dx = valve.flow(x_v, p_l)
    assert f.dq_a_dp_a == pytest.approx(2 * dq_dp, rel=1e-10, abs=1e-25)
    assert 0.5 * (f.dq_a_dx - f.dq_b_dx) == pytest.approx(dq_dx, rel=1e-12)


@pytest.mark.parametrize("x_v, u", [(0.012, 2.0), (0.012, -1.0), (-0.007, 3.0), (-0.007, -4.0)])
@pytest.mark.parametrize("p_a, p_b", [(3.5e6, 3.5e6), (5.2e6, 1.3e6), (6.99e6, 2e3)])
def test_linear_and_orifice_forms_agree_at_the_linearisation_point(valve, x_v, u, p_a, p_b):
    for port, p in zip(valve.ports(x_v, u, p_a, p_b), (p_a, p_b)):
        linear = FlowPort(port.q, port.dq_dp, port.p_lin, port.dq_dt)
        assert port.orifice == 1.0 and port.p_lin == p
        assert port.flow(p, 0.0) == pytest.approx(linear.flow(p, 0.0), rel=1e-12)
        assert port.slope(p, 0.0) == pytest.approx(port.dq_dp, rel=1e-12)
        assert port.rate(p, 0.0) == pytest.approx(port.dq_dt, rel=1e-12)


@pytest.mark.parametrize("x_v, u", [(0.012, 2.0), (-0.007, 3.0), (0.02, -5.0)])
@pytest.mark.parametrize("p_a, p_b", [(3.5e6, 3.5e6), (5.2e6, 1.3e6), (1e6, 6.5e6)])
def test_port_slopes_are_derivatives(valve, x_v, u, p_a, p_b):
    f = valve.flows(x_v, p_a, p_b)
    dp, dx = 10.0, 1e-7
    assert f.dq_a_dp_a == pytest.approx((valve.flows(x_v, p_a + dp, p_b).q_a
                                         - valve.flows(x_v, p_a - dp, p_b).q_a) / (2 * dp), rel=1e-6)
    assert f.dq_b_dp_b == pytest.approx((valve.flows(x_v, p_a, p_b + dp).q_b
                                         - valve.flows(x_v, p_a, p_b - dp).q_b) / (2 * dp), rel=1e-6)
    assert f.dq_a_dx == pytest.approx((valve.flows(x_v + dx, p_a, p_b).q_a
                                       - valve.flows(x_v - dx, p_a, p_b).q_a) / (2 * dx), rel=1e-8)
    assert f.dq_b_dx == pytest.approx((valve.flows(x_v + dx, p_a, p_b).q_b
                                       - valve.flows(x_v - dx, p_a, p_b).q_b) / (2 * dx), rel=1e-8)
    # rates: the spool moves by eq. (1) over a short time dt
    qa, qb = valve.ports(x_v, u, p_a, p_b)
    dt = 1e-6
    ahead = valve.flows(valve.spool_step(x_v, u, dt), p_a, p_b)
    behind = valve.flows(valve.spool_step(x_v, u, -dt), p_a, p_b)
    assert qa.dq_dt == pytest.approx((ahead.q_a - behind.q_a) / (2 * dt), rel=1e-6)
    assert qb.dq_dt == pytest.approx((ahead.q_b - behind.q_b) / (2 * dt), rel=1e-6)
    # and the orifice form's edge rates move the edges with the spool: k(tau) = sqrt(2) C_vK_v x_v(tau)
    assert qa.flow(p_a, dt) == pytest.approx(ahead.q_a, rel=1e-9)
    assert qb.flow(p_b, dt) == pytest.approx(ahead.q_b, rel=1e-9)
