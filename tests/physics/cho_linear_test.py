"""Cho (2001) linear model: Appendix A/B against an independent state-space route, identities, timing."""
from __future__ import annotations

import math

import control
import numpy as np
import pytest

from components.cho_linear import (breakaway_gain, g_fu, g_yu, load_poles, pid_coefficient_map, state_space,
                                   step_response, step_timing)
from scenarios.papers.reproduce_cho import linear_model


@pytest.fixture(scope="module")
def p():
    return linear_model()


@pytest.mark.parametrize("f_hz", [0.1, 3.0, 50.0, 500.0, 5000.0])
def test_appendix_coefficients_equal_state_space(p, f_hz):
    ss = state_space(p)
    s = 2j * math.pi * f_hz
    h = np.asarray(ss(s)).reshape(2)
    assert complex(np.asarray(g_fu(p)(s)).ravel()[0]) == pytest.approx(h[0], rel=1e-9)
    assert complex(np.asarray(g_yu(p)(s)).ravel()[0]) == pytest.approx(h[1], rel=1e-9)


def test_force_zeros_are_the_load_poles(p):
    assert np.allclose(np.sort_complex(g_fu(p).zeros()), np.sort_complex(load_poles(p)), rtol=1e-10)
    assert g_yu(p).zeros().size == 0


def test_step_timing_definitions():
    t = np.linspace(0, 1, 100001)
    y = 1 - np.exp(-t / 0.1)                         # first order, tau = 0.1 s
    rise, delay = step_timing(t, y)
    assert rise == pytest.approx(0.1 * math.log(9), rel=1e-3)     # final value 1 - e^-10
    assert delay == pytest.approx(0.1 * math.log(2), rel=1e-3)


def test_step_response_by_residues(p):
    t = np.linspace(0, 0.3, 3001)
    _, y = control.step_response(g_fu(p), T=t)
    assert np.allclose(step_response(g_fu(p), t), y, rtol=1e-6, atol=1e-6 * abs(y[-1]))


def test_breakaway_is_where_the_real_poles_meet(p):
    kb = breakaway_gain(g_fu(p))
    slow = lambda k: sorted(control.feedback(k * g_fu(p), 1).poles(), key=lambda z: -z.real)[:2]
    below, above = slow(0.98 * kb), slow(1.02 * kb)
    assert all(abs(z.imag) < 1e-6 for z in below)
    assert all(abs(z.imag) > 1e-3 for z in above)


def test_pid_coefficients(p):
    c0, m = pid_coefficient_map(np.asarray(g_fu(p).num[0][0]), np.asarray(g_fu(p).den[0][0]))
    # eq. (3.12): s^6 a0, s^5 a1 fixed; s^4 gets b0 Kd ...; constant b2 Ki
    a = np.asarray(g_fu(p).den[0][0])
    b = np.asarray(g_fu(p).num[0][0])
    assert np.allclose(c0[:6], a) and c0[6] == 0
    assert np.allclose(m[2], [0, 0, b[0]]) and np.allclose(m[6], [0, b[2], 0])
    assert np.linalg.matrix_rank(m) == 3
