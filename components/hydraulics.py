"""Fluid-power laws shared by the components (SI units throughout).

* :func:`orifice_flow` -- the signed square-root (turbulent) orifice law used by
  the throttles of the proportional valve (Cho 2001, eqs. 2.1-2.4) and the
  servovalve (Kim & Chang 1992, eq. 2), with a laminar transition near zero
  pressure drop so that the flow-pressure slope stays finite.
* :func:`signed_power` -- ``sign(p)|p|**n`` regularised near ``p = 0``; used for
  the gear-motor leakage ``(C0 + C1*w) * P_L**n`` (Kim & Chang eq. 7) whose
  exponent n = 0.3 makes ``P_L**(n-1)`` singular at zero and undefined below.
"""
from __future__ import annotations

import math

#: standard atmosphere [Pa]: every pressure in the project is gauge, relative to it (vacuum = -ATMOSPHERE)
ATMOSPHERE = 101325.0


def orifice_flow(coefficient: float, dp: float, p_transition: float) -> tuple[float, float]:
    """Flow through a sharp-edged orifice and its slope with respect to ``dp``.

    ``q = k * dp / (dp**2 + p_t**2)**(1/4)``, which equals the turbulent law
    ``k * sign(dp) * sqrt(|dp|)`` for ``|dp| >> p_t`` (error below 0.5 % for
    ``|dp| > 10 p_t``) and becomes linear (laminar-like) for ``|dp| << p_t``.

    Parameters
    ----------
    coefficient : float
        ``k = C_d * A * sqrt(2/rho)`` [m^3/(s*sqrt(Pa))]; ``A`` the opening area
        (already clipped at zero by the caller). Cho eqs. (2.1)-(2.4).
    dp : float
        Pressure drop across the orifice [Pa], positive in flow direction.
    p_transition : float
        Laminar/turbulent transition pressure ``p_t`` [Pa], > 0.

    Returns
    -------
    (q, dq_ddp) : tuple of float
        Flow [m^3/s] and ``dq/d(dp)`` [m^3/(s*Pa)].
    """
    s = dp * dp + p_transition * p_transition
    r = s ** -0.25
    q = coefficient * dp * r
    dq = coefficient * (0.5 * dp * dp + p_transition * p_transition) * r / s
    return q, dq


def signed_power(p: float, n: float, p_reg: float) -> tuple[float, float]:
    """Regularised ``sign(p)*|p|**n`` and its derivative.

    ``g(p) = p * (p**2 + p_r**2)**((n-1)/2)``: equal to ``p**n`` for
    ``p >> p_r``, odd in ``p`` (defined for negative load pressure, e.g. while
    braking), and with the finite slope ``p_r**(n-1)`` at zero instead of the
    infinite one of ``p**n``.  Kim & Chang eqs. (6)-(7), regularised.
    """
    s = p * p + p_reg * p_reg
    g = p * s ** (0.5 * (n - 1.0))
    dg = s ** (0.5 * (n - 3.0)) * (n * p * p + p_reg * p_reg)
    return g, dg


def smooth_sign(v: float, v_scale: float) -> float:
    """``tanh(v / v_scale)``: a Coulomb-friction sign that is smooth at rest."""
    return math.tanh(v / v_scale)
