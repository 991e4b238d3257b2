import math

import pytest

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
