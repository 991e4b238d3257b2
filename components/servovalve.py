"""Servovalve -- Kim & Chang (1992), eqs. (1)-(2), as a symmetric 4-way critical-centre valve with work ports A, B.

First-order spool driven through a voltage-controlled current source (VCCS)::

    tau_v x_v' + x_v = K_vc u                                     (1)

The spool position is carried, as in the paper (x3 = x_v/K_v), as the
equivalent torque-motor current ``x_v`` [A]; the flow gain ``C_vK_v`` is per
ampere.

Metering edges (the same work-port form as :mod:`components.pressure_valve`; flows
positive *into* port A and into port B)::

    k_e = sqrt(2) C_vK_v x_v                      edge coefficient [m^3/(s*sqrt(Pa))]
    Q_A = [k_e]+ g_e(P_s - p_A) - [-k_e]+ g_e(p_A - P_T)     supply -> A (x_v > 0), A -> tank (x_v < 0)
    Q_B = [-k_e]+ g_e(P_s - p_B) - [k_e]+ g_e(p_B - P_T)     supply -> B (x_v < 0), B -> tank (x_v > 0)

with ``[k]+ = max(k, 0)`` and ``g_e(dp) = dp (dp^2 + (p_tr/2)^2)^(-1/4)``, the orifice law of
:func:`components.hydraulics.orifice_flow` with the edge transition pressure ``p_tr/2``.

Kim & Chang's load flow, eq. (2), extended to both spool directions and any load pressure
(:meth:`Servovalve.flow`)::

    Q_L = C_vK_v x_v g(P_s - P_T - sign(x_v) P_L),     g(dp) = dp (dp^2 + p_tr^2)^(-1/4)

For ``x_v >= 0`` and ``P_L < P_s`` this is the paper's ``C_v K_v x3 sqrt(P_s - P_L)``; for
``P_L > P_s`` the flow reverses instead of becoming NaN.

Why ``Q_L = (Q_A - Q_B)/2`` is eq. (2) exactly when ``p_A + p_B = P_s + P_T``.  Write
``dp0 = P_s - P_T`` and ``P_L = p_A - p_B``; then ``p_A = (P_s + P_T + P_L)/2`` and
``p_B = (P_s + P_T - P_L)/2``, so both open edges see the same drop: for ``x_v >= 0``
``P_s - p_A = p_B - P_T = (dp0 - P_L)/2``, for ``x_v < 0`` ``p_A - P_T = P_s - p_B = (dp0 + P_L)/2``.
Hence ``Q_A = -Q_B`` (the sum ``p_A + p_B`` stays put) and::

    (Q_A - Q_B)/2 = k_e g_e((dp0 - sign(x_v) P_L)/2)

The orifice law is homogeneous: ``g_e(d/2) = (d/2) ((d^2 + p_tr^2)/4)^(-1/4) = g(d)/sqrt(2)``, so with
``k_e = sqrt(2) C_vK_v x_v``::

    (Q_A - Q_B)/2 = C_vK_v x_v g(dp0 - sign(x_v) P_L) = Q_L of eq. (2)

-- at every load pressure, not only in the turbulent limit, which is what fixes ``sqrt(2)`` and
``p_tr/2``.  The slopes follow: ``dQ_A/dp_A = 2 dQ_L/dP_L`` (a chamber of ``V_t/2`` sees twice the
load-port slope of ``V_t``, so the motor's pressure poles are unchanged).  A motor whose chambers do
not start on ``p_A + p_B = P_s + P_T`` drifts back to it (``Q_A + Q_B`` falls with ``p_A + p_B``).
"""
from __future__ import annotations

import math

from .hydraulics import orifice_flow
from .interfaces import FlowPort, ValveFlows
from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal, nonnegative, paper_parameters, positive

SQRT2 = math.sqrt(2.0)

SPECS: tuple[ParamSpec, ...] = (
    positive("supply_pressure", "Pa", "supply pressure P_s"),
    nonnegative("tank_pressure", "Pa", "tank (return) pressure P_T"),
    positive("time_constant", "s", "spool time constant tau_v"),
    positive("current_gain", "A/V", "VCCS gain K_vc"),
    positive("flow_gain", "m3/(A.s.Pa0.5)", "flow gain C_v*K_v per ampere of equivalent spool current"),
    positive("transition_pressure", "Pa", "laminar/turbulent transition pressure of the load-flow law, eq. (2) "
                                         "(each metering edge: half of it)"),
    anyreal("initial_spool", "A", "x_v at t = 0"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Kim & Chang (1992) parameter set from ``params/kim1992.toml``."""
    return paper_parameters("kim1992", "servovalve", SPECS, **overrides)


class Servovalve:
    """Physics of the servovalve (no FMI here). State: ``x_v`` [A]; work ports A and B."""

    def __init__(self, params: ParameterSet):
        p = params
        if p.supply_pressure <= p.tank_pressure:
            raise ParameterError(
                f"servovalve.supply_pressure = {p.supply_pressure:g} Pa must exceed "
                f"tank_pressure = {p.tank_pressure:g} Pa")
        self.params = p
        self.ps, self.pt = p.supply_pressure, p.tank_pressure
        self.dp0 = p.supply_pressure - p.tank_pressure
        self.tau = p.time_constant
        self.kvc = p.current_gain
        self.c = p.flow_gain
        self.p_tr = p.transition_pressure
        #: transition pressure of each metering edge: half the load port's (module docstring)
        self.p_tr_edge = 0.5 * p.transition_pressure

    def spool_rate(self, x_v: float, u: float) -> float:
        """``x_v'`` of eq. (1) [A/s]."""
        return (self.kvc * u - x_v) / self.tau

    def spool_step(self, x_v: float, u: float, h: float, du_dt: float = 0.0) -> float:
        """Exact solution of eq. (1) over ``h`` with the command ``u + du/dt tau`` (held if ``du_dt = 0``)."""
        a = math.exp(-h / self.tau)
        return a * x_v + (1.0 - a) * self.kvc * u + self.kvc * du_dt * (h - self.tau * (1.0 - a))

    def flow(self, x_v: float, p_l: float) -> tuple[float, float, float]:
        """Load flow ``Q_L`` [m^3/s] of eq. (2) generalised, and its slopes dQ/dP_L, dQ/dx_v.

        The load-port form of the symmetric case ``p_A + p_B = P_s + P_T`` (module docstring); the controller
        model and the load-flow references use it."""
        sgn = 1.0 if x_v >= 0.0 else -1.0
        dp = self.dp0 - sgn * p_l
        g, dg = orifice_flow(1.0, dp, self.p_tr)
        q = self.c * x_v * g
        return q, -sgn * self.c * x_v * dg, self.c * g

    def edge_coefficient(self, x_v: float) -> float:
        """``k_e = sqrt(2) C_vK_v x_v`` [m^3/(s*sqrt(Pa))]: supply->A and B->tank open for ``k_e > 0``."""
        return SQRT2 * self.c * x_v

    def flows(self, x_v: float, p_a: float, p_b: float) -> ValveFlows:
        """Net flows into ports A and B and their slopes (module docstring); ``dQ/dx_v`` at ``x_v = 0`` is the
        positive side's, as in :meth:`flow`."""
        ps, pt, ptr = self.ps, self.pt, self.p_tr_edge
        k = self.edge_coefficient(x_v)
        kp, km = (k, 0.0) if k >= 0.0 else (0.0, -k)
        gsa, dsa = orifice_flow(1.0, ps - p_a, ptr)     # supply -> A
        gta, dta = orifice_flow(1.0, p_a - pt, ptr)     # A -> tank
        gsb, dsb = orifice_flow(1.0, ps - p_b, ptr)     # supply -> B
        gtb, dtb = orifice_flow(1.0, p_b - pt, ptr)     # B -> tank
        ke = SQRT2 * self.c
        if x_v >= 0.0:
            dqa_dx, dqb_dx = ke * gsa, -ke * gtb
        else:
            dqa_dx, dqb_dx = ke * gta, -ke * gsb
        return ValveFlows(q_a=kp * gsa - km * gta, q_b=km * gsb - kp * gtb,
                          dq_a_dp_a=-kp * dsa - km * dta, dq_b_dp_b=-km * dsb - kp * dtb,
                          dq_a_dx=dqa_dx, dq_b_dx=dqb_dx)

    def ports(self, x_v: float, u: float, p_a: float, p_b: float) -> tuple[FlowPort, FlowPort]:
        """Supplies to ports A and B at spool ``x_v`` and command ``u``: linearised at ``(p_a, p_b)`` (rates from
        the spool rate of eq. 1) and in orifice form (edges ``+-k_e``, rates ``+-dk_e/dt``, transition ``p_tr/2``;
        exact at any port pressure)."""
        rate = self.spool_rate(x_v, u)
        ke = SQRT2 * self.c
        k, dk, ptr = ke * x_v, ke * rate, self.p_tr_edge
        # only the two open edges flow (the closed ones have [k]+ = 0): the slopes of :meth:`flows`, inlined
        if x_v >= 0.0:
            ga, dga = orifice_flow(1.0, self.ps - p_a, ptr)       # supply -> A
            gb, dgb = orifice_flow(1.0, p_b - self.pt, ptr)       # B -> tank
            qa, sa, qb, sb = k * ga, -k * dga, -k * gb, -k * dgb
        else:
            ga, dga = orifice_flow(1.0, p_a - self.pt, ptr)       # A -> tank
            gb, dgb = orifice_flow(1.0, self.ps - p_b, ptr)       # supply -> B
            qa, sa, qb, sb = k * ga, k * dga, -k * gb, k * dgb
        ps, pt = self.ps, self.pt
        port_a = FlowPort(qa, sa, p_a, ke * ga * rate, k_s=k, dks_dt=dk, p_s=ps, k_t=-k, dkt_dt=-dk, p_t=pt, p_tr=ptr,
                          orifice=1.0)
        port_b = FlowPort(qb, sb, p_b, -ke * gb * rate, k_s=-k, dks_dt=-dk, p_s=ps, k_t=k, dkt_dt=dk, p_t=pt, p_tr=ptr,
                          orifice=1.0)
        return port_a, port_b
