"""Proportional pressure control valve -- Cho (2001), eqs. (2.1)-(2.8), (2.12), (2.16)-(2.17).

A four-land spool with underlap ``u`` on every metering edge, driven by a
proportional solenoid (force ``K_A*K_sol*v_i``) against a centring spring and a
reaction pin that feeds the load pressure back as a force ``A_r*(p_A - p_B)``.

Metering edges (chamber A = cylinder chamber 1, chamber B = chamber 2)::

    Q1 = q(w (u + x_s), P_s - p_A)    supply -> A      (2.1)
    Q2 = q(w (u - x_s), P_s - p_B)    supply -> B      (2.2)
    Q3 = q(w (u + x_s), p_B - P_T)    B -> tank        (2.3)
    Q4 = q(w (u - x_s), p_A - P_T)    A -> tank        (2.4)
    Q_A = Q1 - Q4,  Q_B = Q2 - Q3     net flow into A and into B

with ``q(A, dp) = C_d A sqrt(2|dp|/rho) sign(dp)`` (laminar transition near
``dp = 0``, :func:`components.hydraulics.orifice_flow`), openings
``w (u +- x_s)`` clipped at zero, ``w = pi D_s``.

Spool (2.12), here in the two-chamber form::

    m_s x_s'' + b_s x_s' + k_s x_s = K_F v_i - A_r (p_A - p_B),   K_F = K_A K_sol

The reduced thesis form follows with ``P_T = 0``, ``p_A = (P_s+P_L)/2``,
``p_B = (P_s-P_L)/2`` (2.5, 2.6): ``Q_L = (Q_A - Q_B)/2`` is eq. (2.8), see
:func:`load_flow`; its null gains are eqs. (2.16)-(2.17), see
:func:`null_gains`.

Sign convention: positive ``v_i`` moves the spool positive, opens supply to A
and raises ``P_L = p_A - p_B``; flows are positive *into* the chambers.
"""
from __future__ import annotations

import math
from collections import OrderedDict
import numpy as np
from scipy.linalg import expm

from .hydraulics import orifice_flow
from .interfaces import FlowPort, ValveFlows
from .parameters import ParamSpec, ParameterSet, anyreal, nonnegative, paper_parameters, positive

SPECS: tuple[ParamSpec, ...] = (
    positive("supply_pressure", "Pa", "supply pressure P_s"),
    nonnegative("tank_pressure", "Pa", "tank (return) pressure P_T"),
    ParamSpec("discharge_coefficient", "1", "orifice discharge coefficient C_d", 0.0, 1.0, strict_min=True),
    positive("oil_density", "kg/m3", "oil density rho"),
    positive("spool_diameter", "m", "spool diameter D_s; area gradient w = pi*D_s"),
    nonnegative("underlap", "m", "underlap u of each metering edge"),
    positive("reaction_pin_diameter", "m", "reaction pin diameter d; A_r = pi*d^2/4"),
    positive("spool_mass", "kg", "spool mass m_s"),
    nonnegative("spool_damping", "N.s/m", "spool viscous damping b_s"),
    nonnegative("spring_stiffness", "N/m", "centring spring stiffness k_s"),
    anyreal("solenoid_force_gain", "N/V", "K_A*K_sol: solenoid force per command volt"),
    positive("transition_pressure", "Pa", "laminar/turbulent transition pressure of the orifice law"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Cho (2001) parameter set from ``params/cho2001.toml``."""
    return paper_parameters("cho2001", "pressure_valve", SPECS, **overrides)


#: (m_s, b_s, k_s) -> {step size: the spool's discretisation} (:meth:`ProportionalPressureValve._discretisation`),
#: the most recently built spools only (a study that varies a spool parameter builds a new one per run)
_DISCRETISATIONS: "OrderedDict[tuple[float, float, float], dict[float, tuple]]" = OrderedDict()
#: the spools kept, and the step sizes kept per spool
_SPOOLS_KEPT, _STEPS_KEPT = 16, 256


class ProportionalPressureValve:
    """Physics of the proportional pressure control valve (no FMI here).

    State ``x = (x_s, v_s)``: spool position [m] and velocity [m/s].
    Input: command voltage ``v_i`` [V] and chamber pressures ``p_A, p_B`` [Pa].
    """

    def __init__(self, params: ParameterSet):
        p = params
        if p.supply_pressure <= p.tank_pressure:
            from .parameters import ParameterError
            raise ParameterError(
                f"pressure_valve.supply_pressure = {p.supply_pressure:g} Pa must exceed "
                f"tank_pressure = {p.tank_pressure:g} Pa")
        self.params = p
        self.ps = p.supply_pressure
        self.pt = p.tank_pressure
        self.w = math.pi * p.spool_diameter
        self.u = p.underlap
        self.k_orifice = p.discharge_coefficient * self.w * math.sqrt(2.0 / p.oil_density)
        self.a_r = math.pi * p.reaction_pin_diameter ** 2 / 4.0
        self.m_s, self.b_s, self.k_s = p.spool_mass, p.spool_damping, p.spring_stiffness
        self.k_f = p.solenoid_force_gain
        self.p_tr = p.transition_pressure
        # shared by every valve of the same spool (the discretisation depends on m_s, b_s, k_s and h only): a
        # valve built anew for each run of a study finds the step sizes of the runs before it
        key = (self.m_s, self.b_s, self.k_s)
        self._disc_cache = _DISCRETISATIONS.get(key)
        if self._disc_cache is None:
            self._disc_cache = _DISCRETISATIONS[key] = {}
            if len(_DISCRETISATIONS) > _SPOOLS_KEPT:
                _DISCRETISATIONS.popitem(last=False)      # a valve keeps its own, however long it lives
        _DISCRETISATIONS.move_to_end(key)

    # --- metering edges --------------------------------------------------
    def flows(self, x_s: float, p_a: float, p_b: float) -> ValveFlows:
        """Net chamber flows and their slopes, eqs. (2.1)-(2.4)."""
        k, ptr = self.k_orifice, self.p_tr
        open_plus = self.u + x_s
        open_minus = self.u - x_s
        kp = k * open_plus if open_plus > 0.0 else 0.0
        km = k * open_minus if open_minus > 0.0 else 0.0
        q1, d1 = orifice_flow(kp, self.ps - p_a, ptr)
        q4, d4 = orifice_flow(km, p_a - self.pt, ptr)
        q2, d2 = orifice_flow(km, self.ps - p_b, ptr)
        q3, d3 = orifice_flow(kp, p_b - self.pt, ptr)
        # d/dx of q = k*open*g(dp): k*g(dp) = q/open where open > 0
        g1 = q1 / open_plus if open_plus > 0.0 else 0.0
        g3 = q3 / open_plus if open_plus > 0.0 else 0.0
        g4 = q4 / open_minus if open_minus > 0.0 else 0.0
        g2 = q2 / open_minus if open_minus > 0.0 else 0.0
        return ValveFlows(
            q_a=q1 - q4,
            q_b=q2 - q3,
            dq_a_dp_a=-d1 - d4,
            dq_b_dp_b=-d2 - d3,
            dq_a_dx=g1 + g4,
            dq_b_dx=-g2 - g3,
        )

    def ports(self, x_s: float, v_s: float, p_a: float, p_b: float, flows: ValveFlows | None = None
              ) -> tuple[FlowPort, FlowPort]:
        """Supplies to chambers A and B at spool ``(x_s, v_s)``: linearised at ``(p_a, p_b)`` and in orifice
        form (edges ``k (u +- x_s)``, rates ``+-k v_s``; eqs. 2.1-2.4 at any chamber pressure).  ``flows``:
        :meth:`flows` at the same arguments, if the caller has it already."""
        f = flows if flows is not None else self.flows(x_s, p_a, p_b)
        k = self.k_orifice
        plus, minus, rate = k * (self.u + x_s), k * (self.u - x_s), k * v_s
        common = dict(p_s=self.ps, p_t=self.pt, p_tr=self.p_tr, orifice=1.0)
        qa = FlowPort(f.q_a, f.dq_a_dp_a, p_a, f.dq_a_dx * v_s, k_s=plus, dks_dt=rate, k_t=minus, dkt_dt=-rate,
                      **common)
        qb = FlowPort(f.q_b, f.dq_b_dp_b, p_b, f.dq_b_dx * v_s, k_s=minus, dks_dt=-rate, k_t=plus, dkt_dt=rate,
                      **common)
        return qa, qb

    # --- spool -------------------------------------------------------------
    def spool_force(self, v_i: float, p_a: float, p_b: float) -> float:
        """Net driving force ``K_F v_i - A_r (p_A - p_B)`` [N], eq. (2.12)."""
        return self.k_f * v_i - self.a_r * (p_a - p_b)

    def spool_rhs(self, x: tuple[float, float], v_i: float, p_a: float, p_b: float) -> tuple[float, float]:
        """``d(x_s, v_s)/dt`` of eq. (2.12)."""
        x_s, v_s = x
        acc = (self.spool_force(v_i, p_a, p_b) - self.b_s * v_s - self.k_s * x_s) / self.m_s
        return v_s, acc

    def spool_matrices(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear spool model ``x' = A x + B f`` with ``f`` the driving force."""
        a = np.array([[0.0, 1.0], [-self.k_s / self.m_s, -self.b_s / self.m_s]])
        b = np.array([0.0, 1.0 / self.m_s])
        return a, b

    def has_discretisation(self, h: float) -> bool:
        """Whether the discretisation for step ``h`` is kept already (:meth:`_discretisation` then computes
        nothing, numpy included)."""
        return h in self._disc_cache

    def discretised_steps(self) -> list[float]:
        """The step sizes whose discretisations are kept (oldest first)."""
        return list(self._disc_cache)

    def _discretisation(self, h: float):
        """Exact discretisation of the spool for step ``h`` with a driving force linear in time.

        The spool is linear; over a step its force is ``f0 + f1*tau`` (command and chamber pressures
        extrapolated with their rates), so ``x(t+h) = Phi x + Gamma0 f0 + Gamma1 f1`` is exact and stays
        stable and accurate for the stiff spool pole (about -1e5 1/s) at any ``h``.
        """
        hit = self._disc_cache.get(h)
        if hit is None:
            a, b = self.spool_matrices()
            m = np.zeros((4, 4))
            m[:2, :2] = a * h
            m[:2, 2] = b * h
            m[2, 3] = h            # the force's rate integrates into the force
            e = expm(m)
            # e[:2, 2] = int_0^h e^{A s} B ds;  e[:2, 3] = int_0^h e^{A (h - s)} B s ds (per unit rate)
            hit = (tuple(e[:2, :2].ravel()), (float(e[0, 2]), float(e[1, 2])), (float(e[0, 3]), float(e[1, 3])))
            if len(self._disc_cache) > _STEPS_KEPT:
                self._disc_cache.clear()
            self._disc_cache[h] = hit
        return hit

    def spool_step(self, x: tuple[float, float], v_i: float, p_a: float, p_b: float, h: float,
                   dp_a_dt: float = 0.0, dp_b_dt: float = 0.0, dv_i_dt: float = 0.0) -> tuple[float, float]:
        """Advance the spool state by ``h`` with command ``v_i + dv_i/dt tau`` and pressures ``p + dp/dt tau``:
        the force of eq. (2.12) is then linear in ``tau`` and the step exact."""
        (p11, p12, p21, p22), (g1, g2), (r1, r2) = self._discretisation(h)
        f = self.spool_force(v_i, p_a, p_b)
        df = self.k_f * dv_i_dt - self.a_r * (dp_a_dt - dp_b_dt)
        x_s, v_s = x
        return (p11 * x_s + p12 * v_s + g1 * f + r1 * df,
                p21 * x_s + p22 * v_s + g2 * f + r2 * df)

    def spool_equilibrium(self, v_i: float, p_a: float, p_b: float) -> float:
        """Static spool position for held inputs [m] (requires k_s > 0)."""
        return self.spool_force(v_i, p_a, p_b) / self.k_s

    # --- reduced thesis form -----------------------------------------------
    def load_flow(self, x_s: float, p_l: float) -> float:
        """Load flow ``Q_L`` of eq. (2.8) for the reduced form ``P_1 + P_2 = P_s`` (tank at 0 gauge)."""
        p_a = 0.5 * (self.ps + self.pt + p_l)
        p_b = 0.5 * (self.ps + self.pt - p_l)
        f = self.flows(x_s, p_a, p_b)
        return 0.5 * (f.q_a - f.q_b)


def load_flow_closed_form(params: ParameterSet, x_s: float, p_l: float) -> float:
    """Eq. (2.8) as printed (turbulent law, tank at zero, |x_s| <= u)::

        Q_L = C_d w (u + x_s) sqrt((P_s - P_L)/rho) - C_d w (u - x_s) sqrt((P_s + P_L)/rho)
    """
    w = math.pi * params.spool_diameter
    cd, u, ps, rho = params.discharge_coefficient, params.underlap, params.supply_pressure, params.oil_density
    return cd * w * (u + x_s) * math.sqrt((ps - p_l) / rho) - cd * w * (u - x_s) * math.sqrt((ps + p_l) / rho)


def null_gains(params: ParameterSet) -> tuple[float, float]:
    """Flow gain and flow-pressure coefficient at the null, eqs. (2.16)-(2.17).

    ``K_q0 = 2 C_d w sqrt(P_s/rho)`` [m^2/s] and
    ``K_c0 = C_d w u sqrt(P_s/rho) / P_s`` [m^5/(N*s)] (the thesis's (2.17) is meant as
    ``K_c = -dQ_L/dP_L``).
    """
    w = math.pi * params.spool_diameter
    cd, u, ps, rho = params.discharge_coefficient, params.underlap, params.supply_pressure, params.oil_density
    kq0 = 2.0 * cd * w * math.sqrt(ps / rho)
    kc0 = cd * w * u * math.sqrt(ps / rho) / ps
    return kq0, kc0
