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

Pressures are gauge pressures [Pa] (relative to the 101325 Pa atmosphere).

Cavitation (a pressure floor that conserves mass).  The states are the *liquid
pressures* ``p~_A, p~_B``: what the chamber pressure would be if the oil stayed
liquid; the continuity equations above integrate them exactly.  The chamber
pressure is ``p = P(p~)``, equal to ``p~`` above ``p_vap + w``, the vapour
pressure ``p_vap`` for ``p~ <= p_vap - w``, and the C1 blend
``p_vap + (p~ - p_vap + w)^2 / (4 w)`` in between.  Below the floor the deficit
is a vapour cavity of volume ``V_cav = max(0, p_vap - p~) V / beta``; the term
``+ max(0, p_vap - p~) V'/V`` in ``p~'`` makes it grow by exactly the swept
volume the valve does not fill (``V_cav' = V' - Q``), and it must refill
before the pressure rises again.  Every flow and force is evaluated at ``p``,
so the orifice laws see a real pressure.  ``cavitation = 0`` switches the floor
off (``p = p~``: pure liquid, pressures can fall below zero absolute).
"""
from __future__ import annotations

import math

import numpy as np

from .hydraulics import ATMOSPHERE
from .integrators import expm_kept, exponential_euler_step, serial_blas_begin, serial_blas_end, substeps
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
    anyreal("initial_pressure_a", "Pa", "p_A at t = 0 (gauge)"),
    anyreal("initial_pressure_b", "Pa", "p_B at t = 0 (gauge)"),
    ParamSpec("cavitation", "1", "1: chamber pressures floored at the vapour pressure (mass-conserving "
                                 "cavity), 0: pure liquid", 0.0, 1.0),
    ParamSpec("vapour_pressure", "Pa", "vapour / gas-release pressure of the oil (gauge; -101325 Pa is vacuum)",
              -ATMOSPHERE, 0.0),
    positive("cavitation_width", "Pa", "pressure band of the blend from the liquid law to the floor"),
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
        if p.cavitation not in (0.0, 1.0):
            raise ParameterError(f"cylinder.cavitation = {p.cavitation:g} must be 0 (off) or 1 (on)")
        self.cav = p.cavitation == 1.0
        self.p_vap, self.w_cav = p.vapour_pressure, p.cavitation_width
        for side, p0 in (("a", p.initial_pressure_a), ("b", p.initial_pressure_b)):
            if self.cav and p0 <= self.p_vap:
                raise ParameterError(f"cylinder.initial_pressure_{side} = {p0:g} Pa is at or below the vapour "
                                     f"pressure {self.p_vap:g} Pa (gauge)")

    def initial_state(self) -> np.ndarray:
        """``(p~_A, p~_B, y, v)`` at t = 0: the liquid pressures that give the initial chamber pressures."""
        p = self.params
        return np.array([self.liquid_pressure(p.initial_pressure_a), self.liquid_pressure(p.initial_pressure_b),
                         p.initial_position, 0.0])

    # --- cavitation ----------------------------------------------------------
    def chamber_pressure(self, p_liq: float) -> tuple[float, float]:
        """Chamber pressure ``P(p~)`` [Pa] and its slope ``dP/dp~`` (module docstring)."""
        if not self.cav:
            return p_liq, 1.0
        d, w = p_liq - self.p_vap, self.w_cav
        if d >= w:
            return p_liq, 1.0
        if d <= -w:
            return self.p_vap, 0.0
        return self.p_vap + (d + w) * (d + w) / (4.0 * w), (d + w) / (2.0 * w)

    def liquid_pressure(self, p: float) -> float:
        """Inverse of :meth:`chamber_pressure` for ``p`` above the vapour pressure."""
        d, w = p - self.p_vap, self.w_cav
        if not self.cav or d >= w:
            return p
        return self.p_vap + 2.0 * math.sqrt(w * d) - w

    def pressures(self, x) -> tuple[float, float]:
        """Chamber pressures ``(p_A, p_B)`` [Pa] of state ``x``."""
        return self.chamber_pressure(x[0])[0], self.chamber_pressure(x[1])[0]

    def cavity_volumes(self, x) -> tuple[float, float]:
        """Vapour cavity volumes ``(V_cav_A, V_cav_B)`` [m^3] of state ``x`` (0 while liquid)."""
        if not self.cav:
            return 0.0, 0.0
        y = x[2]
        va, vb = self.va0 + self.aa * y, self.vb0 - self.ab * y
        return (max(0.0, self.p_vap - x[0]) * va / self.beta, max(0.0, self.p_vap - x[1]) * vb / self.beta)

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
        pa, pb = self.pressures(x)
        return self.aa * pa - self.ab * pb - self.fc * math.tanh(x[3] / self.vs)

    # --- dynamics ------------------------------------------------------------
    def rhs(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort):
        """Time derivative and Jacobian of ``(p~_A, p~_B, y, v, tau)``; flows and forces at ``P(p~)``."""
        (pa, sa), (pb, sb) = self.chamber_pressure(x[0]), self.chamber_pressure(x[1])
        y, v = x[2], x[3]
        va = self.va0 + self.aa * y
        vb = self.vb0 - self.ab * y
        ka, kb = self.beta / va, self.beta / vb
        leak = self.ci * (pa - pb)
        dpa = ka * (qa.flow(pa, tau) - self.aa * v - leak)
        dpb = kb * (qb.flow(pb, tau) + self.ab * v + leak)
        # below the floor the deficit is a cavity V_cav = (p_vap - p~) V / beta that must grow by exactly the
        # unfilled swept volume, dV_cav/dt = V' - Q: that asks for the extra term (p_vap - p~) V'/V
        da = max(0.0, self.p_vap - x[0]) if self.cav else 0.0
        db = max(0.0, self.p_vap - x[1]) if self.cav else 0.0
        dpa += da * self.aa * v / va
        dpb -= db * self.ab * v / vb
        fr, dfr = self.friction(v)
        fst, kst, bst = self.stop_force(y, v)
        m = self.mp + load.mass
        acc = (self.aa * pa - self.ab * pb - fr - load.force_at(y, v, tau) - fst) / m
        f = np.array([dpa, dpb, v, acc, 1.0])
        j = np.zeros((5, 5))
        j[0, 0] = ka * (qa.slope(pa, tau) - self.ci) * sa
        j[0, 1] = ka * self.ci * sb
        j[0, 2] = -dpa * self.aa / va
        j[0, 3] = -ka * self.aa
        j[0, 4] = ka * qa.rate(pa, tau)
        j[1, 0] = kb * self.ci * sa
        j[1, 1] = kb * (qb.slope(pb, tau) - self.ci) * sb
        j[1, 2] = dpb * self.ab / vb
        j[1, 3] = kb * self.ab
        j[1, 4] = kb * qb.rate(pb, tau)
        j[2, 3] = 1.0
        if da > 0.0:
            j[0, 0] -= self.aa * v / va
            j[0, 2] -= da * self.aa * v * self.aa / (va * va)
            j[0, 3] += da * self.aa / va
        if db > 0.0:
            j[1, 1] += self.ab * v / vb
            j[1, 2] -= db * self.ab * v * self.ab / (vb * vb)
            j[1, 3] -= db * self.ab / vb
        j[3, 0] = self.aa / m * sa
        j[3, 1] = -self.ab / m * sb
        j[3, 2] = -(load.stiffness + kst) / m
        j[3, 3] = -(dfr + load.damping + bst) / m
        j[3, 4] = -load.dforce_dt / m
        return f, j

    def step_plain(self, x: np.ndarray, h: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort
                   ) -> np.ndarray:
        """Advance the state by ``h`` with the linearised port supplies.

        Exponential Rosenbrock-Euler sub-steps of at most ``max_internal_step``:
        exact while the chambers behave linearly, A-stable for the hydraulic mode.
        The plain form, on :meth:`rhs`'s arrays: :meth:`step` computes the same on floats (the test's
        reference, tests/physics/cylinder_test.py).
        """
        n, dt = substeps(h, self.h_max, "max_internal_step")
        z = np.empty(5)
        z[:4] = x
        z[4] = 0.0
        blas = serial_blas_begin()            # a 6x6 exponential: OpenBLAS's threads only slow it down
        try:
            for _ in range(n):
                f, j = self.rhs(z[:4], z[4], qa, qb, load)
                z = exponential_euler_step(f, j, z, dt)
        finally:
            serial_blas_end(blas)
        return z[:4].copy()

    def pressure_rates_plain(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort):
        """``(dp_A/dt, dp_B/dt)`` of the chamber pressures at state ``x`` (passed to the valve's spool); the
        plain form of :meth:`pressure_rates`."""
        f, _ = self.rhs(x, tau, qa, qb, load)
        return float(f[0]) * self.chamber_pressure(x[0])[1], float(f[1]) * self.chamber_pressure(x[1])[1]

    # --- the same on floats: what the FMU runs -----------------------------------------------------------
    def _derivative(self, x0: float, x1: float, y: float, v: float, tau: float, qa: FlowPort, qb: FlowPort,
                    load: TranslationalLoadPort):
        """:meth:`rhs`'s ``(dp~_A, dp~_B, v')`` by the same expressions, with the terms its Jacobian needs."""
        (pa, sa), (pb, sb) = self.chamber_pressure(x0), self.chamber_pressure(x1)
        va = self.va0 + self.aa * y
        vb = self.vb0 - self.ab * y
        ka, kb = self.beta / va, self.beta / vb
        leak = self.ci * (pa - pb)
        dpa = ka * (qa.flow(pa, tau) - self.aa * v - leak)
        dpb = kb * (qb.flow(pb, tau) + self.ab * v + leak)
        da = max(0.0, self.p_vap - x0) if self.cav else 0.0
        db = max(0.0, self.p_vap - x1) if self.cav else 0.0
        dpa += da * self.aa * v / va
        dpb -= db * self.ab * v / vb
        fr, dfr = self.friction(v)
        fst, kst, bst = self.stop_force(y, v)
        m = self.mp + load.mass
        acc = (self.aa * pa - self.ab * pb - fr - load.force_at(y, v, tau) - fst) / m
        return dpa, dpb, acc, (pa, sa, pb, sb, va, vb, ka, kb, da, db, dfr, kst, bst, m)

    def step(self, x: np.ndarray, h: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort) -> np.ndarray:
        """:meth:`step_plain` on floats: the same sub-steps and expressions, the Jacobian written straight
        into one augmented matrix kept by the object (no arrays made per sub-step but the exponential's)."""
        n, dt = substeps(h, self.h_max, "max_internal_step")
        aug = self.__dict__.get("_aug")
        if aug is None:
            aug = self._aug = np.zeros((6, 6))
            self._aug_top = aug[:4].reshape(-1)      # rows 0-3, a view; rows 4 and 5 stay 0 but aug[4, 5]
            self._expm_work = np.empty((5, 6, 6))
        top, work = self._aug_top, self._expm_work
        aa, ab, ci = self.aa, self.ab, self.ci
        x0, x1, y, v = (float(c) for c in x)
        tau = 0.0
        blas = serial_blas_begin()            # a 6x6 exponential: OpenBLAS's threads only slow it down
        try:
            for _ in range(n):
                dpa, dpb, acc, (pa, sa, pb, sb, va, vb, ka, kb, da, db, dfr, kst, bst, m) = \
                    self._derivative(x0, x1, y, v, tau, qa, qb, load)
                j00 = ka * (qa.slope(pa, tau) - ci) * sa
                j02 = -dpa * aa / va
                j03 = -ka * aa
                j11 = kb * (qb.slope(pb, tau) - ci) * sb
                j12 = dpb * ab / vb
                j13 = kb * ab
                if da > 0.0:
                    j00 -= aa * v / va
                    j02 -= da * aa * v * aa / (va * va)
                    j03 += da * aa / va
                if db > 0.0:
                    j11 += ab * v / vb
                    j12 -= db * ab * v * ab / (vb * vb)
                    j13 -= db * ab / vb
                top[:] = (j00 * dt, ka * ci * sb * dt, j02 * dt, j03 * dt, ka * qa.rate(pa, tau) * dt, dpa * dt,
                          kb * ci * sa * dt, j11 * dt, j12 * dt, j13 * dt, kb * qb.rate(pb, tau) * dt, dpb * dt,
                          0.0, 0.0, 0.0, dt, 0.0, v * dt,
                          aa / m * sa * dt, -ab / m * sb * dt, -(load.stiffness + kst) / m * dt,
                          -(dfr + load.damping + bst) / m * dt, -load.dforce_dt / m * dt, acc * dt)
                aug[4, 5] = dt
                d0, d1, d2, d3, d4 = expm_kept(aug, work)[:5, 5].tolist()
                x0, x1, y, v, tau = x0 + d0, x1 + d1, y + d2, v + d3, tau + d4
        finally:
            serial_blas_end(blas)
        return np.array([x0, x1, y, v])

    def pressure_rates(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: TranslationalLoadPort):
        """``(dp_A/dt, dp_B/dt)`` of the chamber pressures at state ``x`` (passed to the valve's spool):
        :meth:`pressure_rates_plain` without the Jacobian."""
        dpa, dpb, _, terms = self._derivative(float(x[0]), float(x[1]), float(x[2]), float(x[3]), tau, qa, qb, load)
        return dpa * terms[1], dpb * terms[3]
