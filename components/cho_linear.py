"""Linear model of the Cho (2001) force system -- eqs. (2.16)-(2.25), Appendix A and B.

Around the valve null (``x_s = 0``, ``P_L = 0``)::

    Q_L = K_q x_s - K_c P_L                                  (2.19)
    Q_L = A_p s y + V_c/(4 beta) s P_L                       (2.20)
    K_A K_sol v_i - A_r P_L = (m_s s^2 + b_s s + k_s) x_s    (2.22)
    A_p P_L = (m_p s^2 + b_p s + k_p) y                      (2.23)

give ``G_fu(s) = F/v_i`` (2.24, Appendix A; ``F = A_p P_L``) and ``G_yu(s) = y/v_i``
(2.25, Appendix B; ``b0' = K_A K_sol``).  The parameters come from the same
:class:`~components.parameters.ParameterSet` objects the FMUs use, so the linear
model and the co-simulation describe one system.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from .parameters import ParameterSet
from .pressure_valve import null_gains


@dataclass(frozen=True)
class ChoLinearParameters:
    """The lumped constants of the linear model (SI)."""

    kq: float   #: flow gain K_q [m^2/s]
    kc: float   #: flow-pressure coefficient K_c [m^5/(N s)]
    vc: float   #: total volume V_c [m^3]
    beta: float
    ap: float
    ar: float
    mp: float
    bp: float
    kp: float
    ms: float
    bs: float
    ks: float
    kf: float   #: K_A K_sol [N/V]

    @classmethod
    def from_parameters(cls, valve: ParameterSet, cylinder: ParameterSet, load: ParameterSet) -> "ChoLinearParameters":
        kq, kc = null_gains(valve)
        return cls(kq=kq, kc=kc, vc=cylinder.dead_volume_a + cylinder.dead_volume_b, beta=cylinder.bulk_modulus,
                   ap=cylinder.area_a, ar=math.pi * valve.reaction_pin_diameter ** 2 / 4,
                   mp=cylinder.piston_mass + load.mass, bp=cylinder.viscous_friction + load.damping,
                   kp=load.stiffness, ms=valve.spool_mass, bs=valve.spool_damping, ks=valve.spring_stiffness,
                   kf=valve.solenoid_force_gain)


def denominator(p: ChoLinearParameters) -> np.ndarray:
    """``a_0 ... a_5`` of Appendix A (the characteristic polynomial of the open loop)."""
    c = p.vc / (4 * p.beta)
    return np.array([
        c * p.mp * p.ms,
        c * (p.bp * p.ms + p.bs * p.mp) + p.kc * p.mp * p.ms,
        c * (p.bp * p.bs + p.kp * p.ms + p.ks * p.mp) + p.kc * (p.bs * p.mp + p.bp * p.ms) + p.ap ** 2 * p.ms,
        c * (p.bp * p.ks + p.bs * p.kp) + p.kc * (p.bs * p.bp + p.kp * p.ms + p.ks * p.mp) + p.ap ** 2 * p.bs
        + p.ar * p.kq * p.mp,
        c * p.kp * p.ks + p.kc * (p.bp * p.ks + p.bs * p.kp) + p.ap ** 2 * p.ks + p.ar * p.kq * p.bp,
        p.kc * p.kp * p.ks + p.ar * p.kq * p.kp,
    ])


def g_fu(p: ChoLinearParameters) -> control.TransferFunction:
    """``F(s)/v_i(s)`` of eq. (2.24) with the coefficients of Appendix A."""
    g = p.ap * p.kf * p.kq
    return control.tf([g * p.mp, g * p.bp, g * p.kp], denominator(p))


def g_yu(p: ChoLinearParameters) -> control.TransferFunction:
    """``y(s)/v_i(s)`` of eq. (2.25), Appendix B (there normalised by ``K_q A_p``; ``b0' = K_A K_sol``)."""
    return control.tf([p.ap * p.kf * p.kq], denominator(p))


def state_space(p: ChoLinearParameters) -> control.StateSpace:
    """Eqs. (2.19)-(2.23) as a state-space model, states ``(x_s, x_s', P_L, y, y')`` -- an independent route
    to G_fu and G_yu (outputs ``F = A_p P_L`` and ``y``)."""
    c = p.vc / (4 * p.beta)
    a = np.array([
        [0, 1, 0, 0, 0],
        [-p.ks / p.ms, -p.bs / p.ms, -p.ar / p.ms, 0, 0],
        [p.kq / c, 0, -p.kc / c, 0, -p.ap / c],
        [0, 0, 0, 0, 1],
        [0, 0, p.ap / p.mp, -p.kp / p.mp, -p.bp / p.mp],
    ])
    b = np.array([[0], [p.kf / p.ms], [0], [0], [0]])
    cmat = np.array([[0, 0, p.ap, 0, 0], [0, 0, 0, 1, 0]])
    return control.ss(a, b, cmat, np.zeros((2, 1)))


def load_poles(p: ChoLinearParameters) -> np.ndarray:
    """Roots of ``m_p s^2 + b_p s + k_p``: the load the actuator drives."""
    return np.roots([p.mp, p.bp, p.kp])


def step_timing(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Rise time (10 % to 90 % of the final value) and delay time (0 to 50 %) [s].

    The final value is the last sample; the response must be monotone enough that the first crossing
    of each level is meaningful (it is for the overdamped open loop of the thesis).
    """
    yf = y[-1]
    if yf == 0:
        return math.nan, math.nan

    def first(level: float) -> float:
        above = np.nonzero(y / yf >= level)[0]
        if above.size == 0:
            return math.nan
        i = above[0]
        if i == 0:
            return float(t[0])
        y0, y1 = y[i - 1] / yf, y[i] / yf
        return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1]))

    return first(0.9) - first(0.1), first(0.5) - float(t[0])


def step_response(g: control.TransferFunction, t: np.ndarray) -> np.ndarray:
    """Unit-step response by partial fractions of ``g(s)/s`` (exact, fast; simple poles assumed)."""
    from scipy.signal import residue

    num = np.asarray(g.num[0][0], dtype=float)
    den = np.polymul(np.asarray(g.den[0][0], dtype=float), [1.0, 0.0])
    r, p, k = residue(num, den)
    y = np.real(np.exp(np.outer(t, p)) @ r)
    return y


def linear_step_timing(g: control.TransferFunction, t_end: float = 1.0, n: int = 20001) -> tuple[float, float]:
    t = np.linspace(0.0, t_end, n)
    return step_timing(t, step_response(g, t))


def breakaway_gain(g: control.TransferFunction) -> float:
    """P gain at which the two dominant (slowest) real open-loop poles of ``K g`` meet and leave the axis.

    On the real axis between two real poles the locus gain is ``K(s) = -1/g(s)``; the breakaway point is
    its maximum there.
    """
    poles = np.sort(np.real(g.poles()[np.abs(np.imag(g.poles())) < 1e-9]))[::-1]   # slowest first
    if poles.size < 2:
        return math.nan
    hi, lo = poles[0], poles[1]
    s = np.linspace(lo, hi, 20001)[1:-1]
    num, den = np.polyval(g.num[0][0], s), np.polyval(g.den[0][0], s)
    k = -den / num
    k[k <= 0] = np.nan
    if np.all(np.isnan(k)):
        return math.nan
    i = int(np.nanargmax(k))
    # refine on a finer grid around the maximum
    a, b = s[max(i - 2, 0)], s[min(i + 2, s.size - 1)]
    s2 = np.linspace(a, b, 20001)
    k2 = -np.polyval(g.den[0][0], s2) / np.polyval(g.num[0][0], s2)
    return float(np.nanmax(k2))


def bandwidth_hz(g: control.TransferFunction) -> float:
    """Frequency [Hz] where ``|g|`` first falls to ``1/sqrt(2)`` of its DC gain (-3 dB): bracketed on a
    log grid, then solved to 1e-10 relative (the grid alone is 0.23 % coarse)."""
    from scipy.optimize import brentq

    dc = abs(control.dcgain(g))
    w = np.logspace(-1, 5, 6001)
    mag = np.abs(np.asarray(g(1j * w)).ravel())
    below = np.nonzero(mag < dc / math.sqrt(2))[0]
    if not below.size:
        return math.nan
    i = below[0]
    if i == 0:
        return float(w[0] / (2 * math.pi))
    excess = lambda x: abs(complex(np.asarray(g(1j * math.exp(x))).ravel()[0])) - dc / math.sqrt(2)
    return float(math.exp(brentq(excess, math.log(w[i - 1]), math.log(w[i]), xtol=1e-12)) / (2 * math.pi))


def pid_coefficient_map(num: np.ndarray, den: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Closed-loop characteristic polynomial with ``G_c = K_p + K_i/s + K_d s`` (eqs. 3.10-3.12, 4.6-4.7).

    ``Delta(s) = den(s) s + num(s) (K_d s^2 + K_p s + K_i) = c0 + M @ [K_p, K_i, K_d]`` -- returns the
    constant part ``c0`` and the 6x3 matrix ``M`` (highest power first), which say which coefficients
    three gains can set.
    """
    n = len(den)                          # degree + 1 of den; Delta has degree n (= 6)
    c0 = np.polymul(den, [1.0, 0.0])
    cols = []
    for poly in ([1.0, 0.0], [1.0], [1.0, 0.0, 0.0]):      # K_p s, K_i, K_d s^2
        term = np.polymul(num, poly)
        cols.append(np.pad(term, (n + 1 - len(term), 0)))
    return np.pad(c0, (n + 1 - len(c0), 0)), np.column_stack(cols)
