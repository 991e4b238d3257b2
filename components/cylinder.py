"""Double-acting cylinder -- Cho (2001), eqs. (2.9)-(2.11), (2.13), (3.3).

States ``x = (p_A, p_B, y, v)``: chamber pressures [Pa], piston position [m]
and velocity [m/s].  Continuity in each chamber (2.9, 2.10) with the chamber
volume varying with the stroke, optional internal leakage, and the piston
force balance (2.13) with viscous and Coulomb friction, end stops at
``+-stroke`` and a rigidly attached load (its reaction comes through the
:class:`~components.interfaces.TranslationalLoadPort`)::

    V_A = V_A0 + A_A y,  V_B = V_B0 - A_B y
    p_A' = beta/V_A (Q_A - A_A v - C_i (p_A - p_B))
    p_B' = beta/V_B (Q_B + A_B v + C_i (p_A - p_B))
    y'   = v
    (m_p + m_L) v' = A_A p_A - A_B p_B - b_p v - F_c tanh(v/v_s) - F_load - F_stop

Actuator force (3.3): ``F = A_A p_A - A_B p_B - F_c tanh(v/v_s)``.  With equal
areas and ``V_A0 = V_B0 = V_c/2``, subtracting the continuity equations gives
the thesis's reduced form (2.11): ``Q_L = A_p y' + V_c/(4 beta) P_L'``.

End stops: a penalty spring-damper ``k_stop (y -+ stroke) + b_stop v`` acts
beyond ``+-stroke``.
"""
from __future__ import annotations

import math

import numpy as np

from .integrators import exponential_euler_step, substeps
from .interfaces import FlowPort, TranslationalLoadPort
from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal, nonnegative, paper_parameters, positive

SPECS: tuple[ParamSpec, ...] = (
    positive("area_a", "m2", "piston area on the chamber-A side A_A"),
    positive("area_b", "m2", "piston area on the chamber-B side A_B"),
    positive("dead_volume_a", "m3", "chamber-A volume at y = 0 (incl. pipe), V_A0"),
    positive("dead_volume_b", "m3", "chamber-B volume at y = 0 (incl. pipe), V_B0"),
    positive("bulk_modulus", "Pa", "effective bulk modulus of the oil beta"),
    positive("piston_mass", "kg", "mass of the piston (and what moves with it) m_p"),
    nonnegative("viscous_friction", "N.s/m", "viscous friction coefficient b_p"),
    nonnegative("coulomb_friction", "N", "Coulomb friction force F_c (F_f of the thesis)"),
    positive("friction_velocity", "m/s", "velocity scale of the tanh-smoothed Coulomb friction"),
    nonnegative("internal_leakage", "m3/(s.Pa)", "cross-piston leakage coefficient C_i"),
    nonnegative("stroke", "m", "end stops at +-stroke"),
    positive("stop_stiffness", "N/m", "penalty stiffness of the end stops"),
    nonnegative("stop_damping", "N.s/m", "penalty damping of the end stops"),
    anyreal("initial_pressure_a", "Pa", "p_A at t = 0"),
    anyreal("initial_pressure_b", "Pa", "p_B at t = 0"),
    anyreal("initial_position", "m", "y at t = 0"),
    positive("max_internal_step", "s", "largest internal integration sub-step"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Cho (2001) parameter set from ``params/cho2001.toml``."""
    return paper_parameters("cho2001", "cylinder", SPECS, **overrides)


class DoubleActingCylinder:
    """Physics of the double-acting cylinder (no FMI here)."""

    n_states = 4

    def __init__(self, params: ParameterSet):
        p = params
        if abs(p.initial_position) > p.stroke:
            raise ParameterError(
                f"cylinder.initial_position = {p.initial_position:g} m is outside the stroke "
                f"+-{p.stroke:g} m")
        for side, v0, area in (("a", p.dead_volume_a, p.area_a), ("b", p.dead_volume_b, p.area_b)):
            if v0 - area * p.stroke <= 0.0:
                raise ParameterError(
                    f"cylinder.dead_volume_{side} = {v0:g} m3 must exceed area_{side}*stroke = "
                    f"{area * p.stroke:g} m3 (chamber volume would vanish at the end stop)")
        self.params = p
        self.aa, self.ab = p.area_a, p.area_b
        self.va0, self.vb0 = p.dead_volume_a, p.dead_volume_b
        self.beta = p.bulk_modulus
        self.mp = p.piston_mass
        self.bp, self.fc, self.vs = p.viscous_friction, p.coulomb_friction, p.friction_velocity
        self.ci = p.internal_leakage
        self.stroke, self.kst, self.bst = p.stroke, p.stop_stiffness, p.stop_damping
        self.h_max = p.max_internal_step

    def initial_state(self) -> np.ndarray:
        p = self.params
        return np.array([p.initial_pressure_a, p.initial_pressure_b, p.initial_position, 0.0])

    # --- forces --------------------------------------------------------------
    def friction(self, v: float) -> tuple[float, float]:
        """Friction force ``b_p v + F_c tanh(v/v_s)`` [N] and its slope."""
        th = math.tanh(v / self.vs)
        return self.bp * v + self.fc * th, self.bp + self.fc * (1.0 - th * th) / self.vs

    def stop_force(self, y: float, v: float) -> tuple[float, float, float]:
        """End-stop penalty force [N] and its slopes with respect to y and v."""
        if y > self.stroke:
            return self.kst * (y - self.stroke) + self.bst * v, self.kst, self.bst
        if y < -self.stroke:
            return self.kst * (y + self.stroke) + self.bst * v, self.kst, self.bst
        return 0.0, 0.0, 0.0

    def actuator_force(self, x) -> float:
        """``F = A_A p_A - A_B p_B - F_c tanh(v/v_s)`` [N], Cho eq. (3.3)."""
        return self.aa * x[0] - self.ab * x[1] - self.fc * math.tanh(x[3] / self.vs)

    # --- dynamics ------------------------------------------------------------
    def rhs(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort):
        """Time derivative and Jacobian of ``(p_A, p_B, y, v, tau)``."""
        pa, pb, y, v = x[0], x[1], x[2], x[3]
        va = self.va0 + self.aa * y
        vb = self.vb0 - self.ab * y
        ka, kb = self.beta / va, self.beta / vb
        leak = self.ci * (pa - pb)
        dpa = ka * (qa.flow(pa, tau) - self.aa * v - leak)
        dpb = kb * (qb.flow(pb, tau) + self.ab * v + leak)
        fr, dfr = self.friction(v)
        fst, kst, bst = self.stop_force(y, v)
        m = self.mp + load.mass
        acc = (self.aa * pa - self.ab * pb - fr - load.force_at(y, v) - fst) / m
        f = np.array([dpa, dpb, v, acc, 1.0])
        j = np.zeros((5, 5))
        j[0, 0] = ka * (qa.dq_dp - self.ci)
        j[0, 1] = ka * self.ci
        j[0, 2] = -dpa * self.aa / va
        j[0, 3] = -ka * self.aa
        j[0, 4] = ka * qa.dq_dt
        j[1, 0] = kb * self.ci
        j[1, 1] = kb * (qb.dq_dp - self.ci)
        j[1, 2] = dpb * self.ab / vb
        j[1, 3] = kb * self.ab
        j[1, 4] = kb * qb.dq_dt
        j[2, 3] = 1.0
        j[3, 0] = self.aa / m
        j[3, 1] = -self.ab / m
        j[3, 2] = -(load.stiffness + kst) / m
        j[3, 3] = -(dfr + load.damping + bst) / m
        return f, j

    def step(self, x: np.ndarray, h: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort) -> np.ndarray:
        """Advance the state by ``h`` with the linearised port supplies.

        Exponential Rosenbrock-Euler sub-steps of at most ``max_internal_step``:
        exact while the chambers behave linearly, A-stable for the hydraulic mode.
        """
        n, dt = substeps(h, self.h_max, "max_internal_step")
        z = np.empty(5)
        z[:4] = x
        z[4] = 0.0
        for _ in range(n):
            f, j = self.rhs(z[:4], z[4], qa, qb, load)
            z = exponential_euler_step(f, j, z, dt)
        return z[:4].copy()

    def pressure_rates(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort):
        """``(dp_A/dt, dp_B/dt)`` at state ``x`` with the port supplies (passed to the valve's spool)."""
        f, _ = self.rhs(x, tau, qa, qb, load)
        return float(f[0]), float(f[1])
