"""Servovalve -- Kim & Chang (1992), eqs. (1)-(2), generalised to a 4-way critical-centre valve.

First-order spool driven through a voltage-controlled current source (VCCS)::

    tau_v x_v' + x_v = K_vc u                                     (1)

The spool position is carried, as in the paper (x3 = x_v/K_v), as the
equivalent torque-motor current ``x_v`` [A]; the flow gain ``C_vK_v`` is per
ampere.  Load flow (2), extended to both spool directions and to any load
pressure::

    Q_L = C_vK_v x_v q(P_s - P_T - sign(x_v) P_L)

with ``q(dp) = sign(dp) sqrt(|dp|)`` (laminar transition near zero drop,
:func:`components.hydraulics.orifice_flow`).  For ``x_v >= 0`` and
``P_L < P_s`` this is the paper's ``C_v K_v x3 sqrt(P_s - P_L)``; for
``P_L > P_s`` the flow reverses instead of becoming NaN.
"""
from __future__ import annotations

import math

from .hydraulics import orifice_flow
from .interfaces import FlowPort
from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal, nonnegative, paper_parameters, positive

SPECS: tuple[ParamSpec, ...] = (
    positive("supply_pressure", "Pa", "supply pressure P_s"),
    nonnegative("tank_pressure", "Pa", "tank (return) pressure P_T"),
    positive("time_constant", "s", "spool time constant tau_v"),
    positive("current_gain", "A/V", "VCCS gain K_vc"),
    positive("flow_gain", "m3/(A.s.Pa0.5)", "flow gain C_v*K_v per ampere of equivalent spool current"),
    positive("transition_pressure", "Pa", "laminar/turbulent transition pressure of the orifice law"),
    anyreal("initial_spool", "A", "x_v at t = 0"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Kim & Chang (1992) parameter set from ``params/kim1992.toml``."""
    return paper_parameters("kim1992", "servovalve", SPECS, **overrides)


class Servovalve:
    """Physics of the servovalve (no FMI here). State: ``x_v`` [A]."""

    def __init__(self, params: ParameterSet):
        p = params
        if p.supply_pressure <= p.tank_pressure:
            raise ParameterError(
                f"servovalve.supply_pressure = {p.supply_pressure:g} Pa must exceed "
                f"tank_pressure = {p.tank_pressure:g} Pa")
        self.params = p
        self.dp0 = p.supply_pressure - p.tank_pressure
        self.tau = p.time_constant
        self.kvc = p.current_gain
        self.c = p.flow_gain
        self.p_tr = p.transition_pressure

    def spool_rate(self, x_v: float, u: float) -> float:
        """``x_v'`` of eq. (1) [A/s]."""
        return (self.kvc * u - x_v) / self.tau

    def spool_step(self, x_v: float, u: float, h: float, du_dt: float = 0.0) -> float:
        """Exact solution of eq. (1) over ``h`` with the command ``u + du/dt tau`` (held if ``du_dt = 0``)."""
        a = math.exp(-h / self.tau)
        return a * x_v + (1.0 - a) * self.kvc * u + self.kvc * du_dt * (h - self.tau * (1.0 - a))

    def flow(self, x_v: float, p_l: float) -> tuple[float, float, float]:
        """Load flow ``Q_L`` [m^3/s] and its slopes dQ/dP_L, dQ/dx_v, eq. (2) generalised."""
        sgn = 1.0 if x_v >= 0.0 else -1.0
        dp = self.dp0 - sgn * p_l
        g, dg = orifice_flow(1.0, dp, self.p_tr)
        q = self.c * x_v * g
        return q, -sgn * self.c * x_v * dg, self.c * g

    def port(self, x_v: float, u: float, p_l: float) -> FlowPort:
        """Linearised supply to the motor at spool ``x_v``, command ``u``, load pressure ``p_l``."""
        q, dq_dp, dq_dx = self.flow(x_v, p_l)
        rate = self.spool_rate(x_v, u)
        # orifice form: Q_L = c [x_v]+ g(dp0 - P_L) - c [-x_v]+ g(P_L + dp0)  (eq. 2 for both spool signs)
        return FlowPort(q, dq_dp, p_l, dq_dx * rate, k_s=self.c * x_v, dks_dt=self.c * rate, p_s=self.dp0,
                        k_t=-self.c * x_v, dkt_dt=-self.c * rate, p_t=-self.dp0, p_tr=self.p_tr, orifice=1.0)
