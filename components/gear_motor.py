"""Gear motor with nonlinear losses -- Kim & Chang (1992), eqs. (3)-(8), with two chambers (ports A, B).

States ``(omega, p_A, p_B, theta)``; chambers of ``V_A = V_B = V_t/2``, internal leakage from A to B,
``P_L = p_A - p_B``::

    V_t/(2 beta_e) p_A' = Q_A - D_m omega - Q_i                                 (3), (6), (7) per chamber
    V_t/(2 beta_e) p_B' = Q_B + D_m omega + Q_i
    (J_m + J_L) omega'  = D_m P_L - T_f(omega) - T_L                            (4), (5), (8)
    theta' = omega

    Q_i        = (C_0 + C_1 |omega|) g(P_L)                 internal leakage A -> B
    T_f(omega) = B_0 omega + B_1 omega |omega| + B_2 omega^3 + T_c tanh(omega/w_s)
    g(P_L)     = P_L (P_L^2 + p_r^2)^((n-1)/2)      (regularised P_L^n, n = 0.3)

Subtracting the chamber equations gives the paper's one-state load-port form, eq. (3)::

    V_t/(2 beta_e) (p_A' - p_B') = Q_A - Q_B - 2 D_m omega - 2 Q_i
    V_t/(4 beta_e) P_L'          = Q_L - D_m omega - Q_i,      Q_L = (Q_A - Q_B)/2

and adding them ``V_t/(2 beta_e) (p_A + p_B)' = Q_A + Q_B``: with the symmetric valve of
:mod:`components.servovalve` started on ``p_A + p_B = P_s + P_T`` the sum stays there, ``Q_L`` is
eq. (2) and the two-chamber motor is exactly the paper's model.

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
    anyreal("initial_pressure_a", "Pa", "p_A at t = 0 (gauge)"),
    anyreal("initial_pressure_b", "Pa", "p_B at t = 0 (gauge)"),
    positive("max_internal_step", "s", "largest internal RK4 sub-step"),
)


def default_parameters(**overrides: float) -> ParameterSet:
    """Kim & Chang (1992) parameter set from ``params/kim1992.toml``."""
    return paper_parameters("kim1992", "gear_motor", SPECS, **overrides)


#: RK4 is stable for h*|lambda| < 2.78; sub-steps keep h*|lambda| below this
RK4_STEP_LIMIT = 1.5


class GearMotor:
    """Physics of the gear motor (no FMI here)."""

    n_states = 4

    def __init__(self, params: ParameterSet):
        p = params
        self.params = p
        self.dm = p.displacement
        #: load-port pressure stiffness 4 beta_e / V_t of eq. (3) (each chamber: kp/2 = beta_e / (V_t/2))
        self.kp = 4.0 * p.bulk_modulus / p.volume
        self.kc = 2.0 * p.bulk_modulus / p.volume
        self.jm = p.rotor_inertia
        self.b0, self.b1, self.b2 = p.friction_b0, p.friction_b1, p.friction_b2
        self.tc, self.ws = p.coulomb_friction, p.friction_speed
        self.c0, self.c1, self.n, self.pr = p.leakage_c0, p.leakage_c1, p.leakage_exponent, p.leakage_reg_pressure
        self.h_max = p.max_internal_step

    def initial_state(self) -> list[float]:
        """``(omega, p_A, p_B, theta)`` at t = 0."""
        p = self.params
        return [p.initial_speed, p.initial_pressure_a, p.initial_pressure_b, 0.0]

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
        """Internal leakage A -> B ``(C_0 + C_1|w|) g(P_L)`` [m^3/s] at ``P_L = p`` and its slope dQ/dP_L,
        eqs. (6), (7)."""
        g, dg = signed_power(p, self.n, self.pr)
        c = self.c0 + self.c1 * abs(w)
        return c * g, c * dg

    def derivative_function(self, qa: FlowPort, qb: FlowPort, load: RotationalLoadPort):
        """``f(omega, p_A, p_B, tau) -> (omega', p_A', p_B')`` for one step's port supplies (eqs. 3-8 per chamber).

        All constants are bound once so the RK4 stages cost only arithmetic.
        """
        dm, kc, jt = self.dm, self.kc, self.jm + load.inertia
        b0, b1, b2, tc, ws = self.b0, self.b1, self.b2, self.tc, self.ws
        c0, c1, pr2, e = self.c0, self.c1, self.pr * self.pr, 0.5 * (self.n - 1.0)
        bl = load.damping
        t0 = load.torque - bl * load.omega_lin
        tanh = math.tanh

        def supply(q: FlowPort):
            """``Q(p, tau)`` of one port as a closure (FlowPort.flow without the attribute look-ups)."""
            if q.orifice:
                ks0, ksr, ps = q.k_s - q.dks_dt * q.tau_lin, q.dks_dt, q.p_s
                kt0, ktr, pt = q.k_t - q.dkt_dt * q.tau_lin, q.dkt_dt, q.p_t
                ptr2 = q.p_tr * q.p_tr

                def flow(p: float, tau: float) -> float:
                    ks, kt = ks0 + ksr * tau, kt0 + ktr * tau
                    out = 0.0
                    if ks > 0.0:
                        d = ps - p
                        out += ks * d * (d * d + ptr2) ** -0.25
                    if kt > 0.0:
                        d = p - pt
                        out -= kt * d * (d * d + ptr2) ** -0.25
                    return out
            else:
                qs, qt = q.dq_dp, q.dq_dt
                q0 = q.q - qs * q.p_lin - qt * q.tau_lin       # FlowPort.flow(p, tau) = q0 + qs p + qt tau

                def flow(p: float, tau: float) -> float:
                    return q0 + qs * p + qt * tau
            return flow

        if qa.orifice and qb.orifice:
            # both ports in orifice form (a valve that publishes its edges): inlined, the RK4 stages' hot path
            sa0, sar = qa.k_s - qa.dks_dt * qa.tau_lin, qa.dks_dt        # edge k(tau) = k0 + rate * tau
            ta0, tar = qa.k_t - qa.dkt_dt * qa.tau_lin, qa.dkt_dt
            sb0, sbr = qb.k_s - qb.dks_dt * qb.tau_lin, qb.dks_dt
            tb0, tbr = qb.k_t - qb.dkt_dt * qb.tau_lin, qb.dkt_dt
            psa, pta, ra2 = qa.p_s, qa.p_t, qa.p_tr * qa.p_tr
            psb, ptb, rb2 = qb.p_s, qb.p_t, qb.p_tr * qb.p_tr

            def f(w: float, pa: float, pb: float, tau: float) -> tuple[float, float, float]:
                aw = abs(w)
                p = pa - pb
                friction = w * (b0 + b1 * aw + b2 * w * w) + (tc * tanh(w / ws) if tc else 0.0)
                leak = (c0 + c1 * aw) * p * (p * p + pr2) ** e
                dw = (dm * p - friction - t0 - bl * w) / jt
                displaced = dm * w + leak
                q_a = q_b = 0.0
                k = sa0 + sar * tau
                if k > 0.0:
                    d = psa - pa
                    q_a += k * d * (d * d + ra2) ** -0.25
                k = ta0 + tar * tau
                if k > 0.0:
                    d = pa - pta
                    q_a -= k * d * (d * d + ra2) ** -0.25
                k = sb0 + sbr * tau
                if k > 0.0:
                    d = psb - pb
                    q_b += k * d * (d * d + rb2) ** -0.25
                k = tb0 + tbr * tau
                if k > 0.0:
                    d = pb - ptb
                    q_b -= k * d * (d * d + rb2) ** -0.25
                return dw, kc * (q_a - displaced), kc * (q_b + displaced)

            return f

        flow_a, flow_b = supply(qa), supply(qb)

        def f(w: float, pa: float, pb: float, tau: float) -> tuple[float, float, float]:
            aw = abs(w)
            p = pa - pb
            friction = w * (b0 + b1 * aw + b2 * w * w) + (tc * tanh(w / ws) if tc else 0.0)
            leak = (c0 + c1 * aw) * p * (p * p + pr2) ** e
            dw = (dm * p - friction - t0 - bl * w) / jt
            displaced = dm * w + leak
            return dw, kc * (flow_a(pa, tau) - displaced), kc * (flow_b(pb, tau) + displaced)

        return f

    def rhs(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: RotationalLoadPort) -> list[float]:
        """``d(omega, p_A, p_B, theta)/dt`` with the port supplies and the linearised load."""
        dw, dpa, dpb = self.derivative_function(qa, qb, load)(x[0], x[1], x[2], tau)
        return [dw, dpa, dpb, x[0]]

    def pressure_rates(self, x, tau: float, qa: FlowPort, qb: FlowPort, load: RotationalLoadPort):
        """``(dp_A/dt, dp_B/dt)`` at state ``x``, ``tau`` into the step (passed to a valve's spool)."""
        _, dpa, dpb = self.derivative_function(qa, qb, load)(x[0], x[1], x[2], tau)
        return dpa, dpb

    @staticmethod
    def _port_slope(q: FlowPort) -> float:
        """Largest ``|dQ/dp|`` of a port over the step: the linear slope, or the orifice law's steepest, at
        zero drop: ``k / sqrt(p_tr)``."""
        slope = abs(q.dq_dp)
        if q.orifice:
            k_open = max(abs(q.k_s), abs(q.k_t))
            slope = max(slope, k_open / math.sqrt(q.p_tr))
        return slope

    def stiffness_estimate(self, x, qa: FlowPort, qb: FlowPort, load: RotationalLoadPort) -> float:
        """Bound on the local eigenvalue magnitudes [1/s], to choose stable RK4 sub-steps.

        Pressure block ``kc [[s_A - L', L'], [L', s_B - L']]`` (``L'`` the leakage slope): its eigenvalues are
        bounded by ``kc (max|s| + 2 L')``, which for the symmetric valve (``|s_A| = |s_B| = 2 |dQ_L/dP_L|``) is
        ``kp (|dQ_L/dP_L| + L')``, the one-chamber bound: the same sub-steps as the load-port model.
        """
        w = x[0]
        _, dleak = self.leakage(w, x[1] - x[2])
        j = self.jm + load.inertia
        slope = max(self._port_slope(qa), self._port_slope(qb))
        pressure_pole = self.kc * (slope + 2.0 * dleak)
        speed_pole = abs(self.friction_slope(w) + load.damping) / j
        hydraulic_mode = math.sqrt(self.kp * self.dm * self.dm / j)
        return pressure_pole + speed_pole + hydraulic_mode

    def step(self, x, h: float, qa: FlowPort, qb: FlowPort, load: RotationalLoadPort, f=None) -> list[float]:
        """Advance by ``h``: RK4 sub-steps, no larger than ``max_internal_step`` and stable (``f``: the
        :meth:`derivative_function` of these ports, if the caller has it already)."""
        lam = self.stiffness_estimate(x, qa, qb, load)
        h_lim = min(self.h_max, RK4_STEP_LIMIT / lam) if lam > 0.0 else self.h_max
        try:
            n, dt = substeps(h, h_lim)
        except SubstepLimitError as exc:
            raise SubstepLimitError(f"{exc} (stiffness {lam:.3g} 1/s at omega = {x[0]:.4g} rad/s, p_A = {x[1]:.4g} "
                                    f"Pa, p_B = {x[2]:.4g} Pa, valve slopes dQ_A/dp_A = {qa.dq_dp:.3g}, dQ_B/dp_B = "
                                    f"{qb.dq_dp:.3g} m3/(s.Pa))") from None
        if f is None:
            f = self.derivative_function(qa, qb, load)
        w, pa, pb, th = x
        half = 0.5 * dt
        for i in range(n):
            tau = i * dt
            a1, b1, c1 = f(w, pa, pb, tau)
            a2, b2, c2 = f(w + half * a1, pa + half * b1, pb + half * c1, tau + half)
            a3, b3, c3 = f(w + half * a2, pa + half * b2, pb + half * c2, tau + half)
            a4, b4, c4 = f(w + dt * a3, pa + dt * b3, pb + dt * c3, tau + dt)
            # theta' = omega, integrated with the same stages
            th += dt / 6.0 * (w + 2.0 * (w + half * a1) + 2.0 * (w + half * a2) + (w + dt * a3))
            w += dt / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            pa += dt / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            pb += dt / 6.0 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        return [w, pa, pb, th]
