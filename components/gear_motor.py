"""Gear motor with nonlinear losses -- Kim & Chang (1992), eqs. (3)-(8).

States ``(omega, P_L, theta)``::

    V_t/(4 beta_e) P_L' = Q_L - D_m omega - (C_0 + C_1 |omega|) g(P_L)      (3), (6), (7)
    (J_m + J_L) omega'  = D_m P_L - T_f(omega) - T_L                        (4), (5), (8)
    theta' = omega

    T_f(omega) = B_0 omega + B_1 omega |omega| + B_2 omega^3 + T_c tanh(omega/w_s)
    g(P_L)     = P_L (P_L^2 + p_r^2)^((n-1)/2)      (regularised P_L^n, n = 0.3)

For ``omega >= 0`` and ``P_L >> p_r`` these are the paper's equations
(8): ``B_0 w + B_1 w^2 + B_2 w^3`` and (7): ``(C_0 + C_1 w) P_L^n``; the
absolute values make friction and leakage odd so that reversal is physical.
The paper's eq. (9) prints ``-D_m/J_t x2`` in the speed equation; that contradicts
eq. (4) and makes the open loop a saddle, so eq. (4) is used (an error of the printed text).
``T_c`` (0.117 N*m, Sec. 5.2) is not in the paper's model (8); it defaults to 0.
"""
from __future__ import annotations

import math

from .hydraulics import signed_power
from .integrators import SubstepLimitError, substeps
from .interfaces import FlowPort, RotationalLoadPort
from .parameters import ParamSpec, ParameterSet, anyreal, nonnegative, paper_parameters, positive

SPECS: tuple[ParamSpec, ...] = (
    positive("displacement", "m3/rad", "motor displacement D_m"),
    positive("volume", "m3", "total compressed volume V_t"),
    positive("bulk_modulus", "Pa", "effective bulk modulus beta_e"),
    positive("rotor_inertia", "kg.m2", "inertia turning with the motor shaft J_m"),
    anyreal("friction_b0", "N.m.s/rad", "viscous friction coefficient B_0"),
    anyreal("friction_b1", "N.m.s2/rad2", "quadratic friction coefficient B_1"),
    anyreal("friction_b2", "N.m.s3/rad3", "cubic friction coefficient B_2"),
    nonnegative("coulomb_friction", "N.m", "Coulomb friction torque T_c"),
    positive("friction_speed", "rad/s", "speed scale of the tanh-smoothed Coulomb friction"),
    nonnegative("leakage_c0", "m3/(s.Pa^n)", "leakage coefficient C_0 (flow = (C_0 + C_1|w|) P_L^n)"),
    nonnegative("leakage_c1", "m3/(rad.Pa^n)", "speed-dependent leakage coefficient C_1"),
    ParamSpec("leakage_exponent", "1", "leakage pressure exponent n", 0.0, 1.0, strict_min=True),
    positive("leakage_reg_pressure", "Pa", "regularisation pressure p_r of P_L^n near zero"),
    anyreal("initial_speed", "rad/s", "omega at t = 0"),
    anyreal("initial_pressure", "Pa", "P_L at t = 0"),
    positive("max_internal_step", "s", "largest internal RK4 sub-step"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Kim & Chang (1992) parameter set from ``params/kim1992.toml``."""
    return paper_parameters("kim1992", "gear_motor", SPECS, **overrides)


#: RK4 is stable for h*|lambda| < 2.78; sub-steps keep h*|lambda| below this
RK4_STEP_LIMIT = 1.5


class GearMotor:
    """Physics of the gear motor (no FMI here)."""

    n_states = 3

    def __init__(self, params: ParameterSet):
        p = params
        self.params = p
        self.dm = p.displacement
        self.kp = 4.0 * p.bulk_modulus / p.volume
        self.jm = p.rotor_inertia
        self.b0, self.b1, self.b2 = p.friction_b0, p.friction_b1, p.friction_b2
        self.tc, self.ws = p.coulomb_friction, p.friction_speed
        self.c0, self.c1, self.n, self.pr = p.leakage_c0, p.leakage_c1, p.leakage_exponent, p.leakage_reg_pressure
        self.h_max = p.max_internal_step

    def initial_state(self) -> list[float]:
        return [self.params.initial_speed, self.params.initial_pressure, 0.0]

    def friction(self, w: float) -> float:
        """Friction torque ``T_f(omega)`` [N*m], eqs. (5), (8)."""
        return w * (self.b0 + self.b1 * abs(w) + self.b2 * w * w) + self.tc * math.tanh(w / self.ws)

    def friction_slope(self, w: float) -> float:
        th = math.tanh(w / self.ws)
        return self.b0 + 2.0 * self.b1 * abs(w) + 3.0 * self.b2 * w * w + self.tc * (1.0 - th * th) / self.ws

    def friction_curvature(self, w: float) -> float:
        """Second derivative of ``T_f`` with respect to omega."""
        th = math.tanh(w / self.ws)
        sgn = 1.0 if w >= 0.0 else -1.0
        return 2.0 * self.b1 * sgn + 6.0 * self.b2 * w - 2.0 * self.tc * th * (1.0 - th * th) / self.ws ** 2

    def leakage_speed_slope(self, w: float, p: float) -> float:
        """Derivative of the leakage flow with respect to omega [m^3/rad]."""
        g, _ = signed_power(p, self.n, self.pr)
        return self.c1 * (1.0 if w >= 0.0 else -1.0) * g

    def leakage(self, w: float, p: float) -> tuple[float, float]:
        """Leakage flow ``(C_0 + C_1|w|) g(P_L)`` [m^3/s] and its slope dQ/dP_L, eqs. (6), (7)."""
        g, dg = signed_power(p, self.n, self.pr)
        c = self.c0 + self.c1 * abs(w)
        return c * g, c * dg

    def derivative_function(self, q: FlowPort, load: RotationalLoadPort):
        """``f(omega, P_L, tau) -> (omega', P_L')`` for one step's port supplies (eqs. 4, 7, 8).

        All constants are bound once so the RK4 stages cost only arithmetic.
        """
        dm, kp, jt = self.dm, self.kp, self.jm + load.inertia
        b0, b1, b2, tc, ws = self.b0, self.b1, self.b2, self.tc, self.ws
        c0, c1, pr2, e = self.c0, self.c1, self.pr * self.pr, 0.5 * (self.n - 1.0)
        qs, qt = q.dq_dp, q.dq_dt
        q0 = q.q - qs * q.p_lin - qt * q.tau_lin       # FlowPort.flow(p, tau) = q0 + qs p + qt tau
        orifice = q.orifice
        ks0, ksr, ps = q.k_s - q.dks_dt * q.tau_lin, q.dks_dt, q.p_s
        kt0, ktr, pt = q.k_t - q.dkt_dt * q.tau_lin, q.dkt_dt, q.p_t
        ptr2 = q.p_tr * q.p_tr
        bl = load.damping
        t0 = load.torque - bl * load.omega_lin
        tanh = math.tanh

        def f(w: float, p: float, tau: float) -> tuple[float, float]:
            aw = abs(w)
            friction = w * (b0 + b1 * aw + b2 * w * w) + (tc * tanh(w / ws) if tc else 0.0)
            leak = (c0 + c1 * aw) * p * (p * p + pr2) ** e
            dw = (dm * p - friction - t0 - bl * w) / jt
            if orifice:                                # orifice form of the supply (FlowPort.flow)
                ks, kt = ks0 + ksr * tau, kt0 + ktr * tau
                supply = 0.0
                if ks > 0.0:
                    d = ps - p
                    supply += ks * d * (d * d + ptr2) ** -0.25
                if kt > 0.0:
                    d = p - pt
                    supply -= kt * d * (d * d + ptr2) ** -0.25
            else:
                supply = q0 + qs * p + qt * tau
            dp = kp * (supply - dm * w - leak)
            return dw, dp

        return f

    def rhs(self, x, tau: float, q: FlowPort, load: RotationalLoadPort) -> list[float]:
        """``d(omega, P_L, theta)/dt`` with the linearised valve supply and load."""
        dw, dp = self.derivative_function(q, load)(x[0], x[1], tau)
        return [dw, dp, x[0]]

    def stiffness_estimate(self, x, q: FlowPort, load: RotationalLoadPort) -> float:
        """Bound on the local eigenvalue magnitudes [1/s], to choose stable RK4 sub-steps."""
        w, p = x[0], x[1]
        _, dleak = self.leakage(w, p)
        j = self.jm + load.inertia
        slope = abs(q.dq_dp)
        if q.orifice:                 # the orifice law's steepest slope, at zero drop: k / sqrt(p_tr)
            k_open = max(abs(q.k_s), abs(q.k_t))
            slope = max(slope, k_open / math.sqrt(q.p_tr))
        pressure_pole = self.kp * (slope + dleak)
        speed_pole = abs(self.friction_slope(w) + load.damping) / j
        hydraulic_mode = math.sqrt(self.kp * self.dm * self.dm / j)
        return pressure_pole + speed_pole + hydraulic_mode

    def step(self, x, h: float, q: FlowPort, load: RotationalLoadPort) -> list[float]:
        """Advance by ``h``: RK4 sub-steps, no larger than ``max_internal_step`` and stable."""
        lam = self.stiffness_estimate(x, q, load)
        h_lim = min(self.h_max, RK4_STEP_LIMIT / lam) if lam > 0.0 else self.h_max
        try:
            n, dt = substeps(h, h_lim)
        except SubstepLimitError as exc:
            raise SubstepLimitError(f"{exc} (stiffness {lam:.3g} 1/s at omega = {x[0]:.4g} rad/s, P_L = {x[1]:.4g} "
                                    f"Pa, valve slope dQ_L/dP_L = {q.dq_dp:.3g} m3/(s.Pa))") from None
        f = self.derivative_function(q, load)
        w, p, th = x
        half = 0.5 * dt
        for i in range(n):
            tau = i * dt
            a1, b1 = f(w, p, tau)
            a2, b2 = f(w + half * a1, p + half * b1, tau + half)
            a3, b3 = f(w + half * a2, p + half * b2, tau + half)
            a4, b4 = f(w + dt * a3, p + dt * b3, tau + dt)
            # theta' = omega, integrated with the same stages
            th += dt / 6.0 * (w + 2.0 * (w + half * a1) + 2.0 * (w + half * a2) + (w + dt * a3))
            w += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            p += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        return [w, p, th]
