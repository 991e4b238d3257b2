import math

import pytest

from components.hydraulics import orifice_flow, signed_power


@pytest.mark.parametrize("dp", [1e5, 3.5e6, -2e6, 7e6])
def test_orifice_matches_turbulent_law_far_from_zero(dp):
    k, pt = 2.3e-6, 1e4
    q, _ = orifice_flow(k, dp, pt)
    exact = k * math.copysign(math.sqrt(abs(dp)), dp)
    # (1 + (p_t/dp)^2)^(-1/4) = 1 - (p_t/dp)^2/4 + ...
    assert q == pytest.approx(exact, rel=0.26 * (pt / dp) ** 2 + 1e-12)
    assert abs(q) < abs(exact)


@pytest.mark.parametrize("dp", [-1e6, -50.0, 0.0, 30.0, 2e4, 5e6])
def test_orifice_slope_is_the_derivative(dp):
    k, pt = 1.7e-6, 1e4
    h = max(abs(dp), pt) * 1e-6
    num = (orifice_flow(k, dp + h, pt)[0] - orifice_flow(k, dp - h, pt)[0]) / (2 * h)
    assert orifice_flow(k, dp, pt)[1] == pytest.approx(num, rel=1e-6)


def test_orifice_slope_finite_at_zero():
    q, dq = orifice_flow(1e-6, 0.0, 1e4)
    assert q == 0.0 and math.isfinite(dq) and dq > 0


@pytest.mark.parametrize("p", [-3e6, -1.0, 0.0, 5e3, 2e6])
def test_signed_power_value_and_slope(p):
    n, pr = 0.3, 1e4
    g, dg = signed_power(p, n, pr)
    if abs(p) > 100 * pr:
        assert g == pytest.approx(math.copysign(abs(p) ** n, p), rel=1e-3)
    h = max(abs(p), pr) * 1e-6
    num = (signed_power(p + h, n, pr)[0] - signed_power(p - h, n, pr)[0]) / (2 * h)
    assert dg == pytest.approx(num, rel=1e-6)
    assert signed_power(-p, n, pr)[0] == pytest.approx(-g)
