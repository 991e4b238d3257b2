"""Kim & Chang (1992) eqs. (1)-(8) in the paper's one-state load-port form, written out here on purpose.

An independent check of the two-chamber servovalve + gear motor (components.servovalve, components.gear_motor):
nothing below calls the physics under test; only the parameter values come from ``params/kim1992.toml``.
States ``(x_v, omega, P_L, theta)``::

    tau_v x_v' = K_vc u - x_v                                              (1)
    Q_L = C_vK_v x_v g(P_s - P_T - sign(x_v) P_L),  g(d) = d (d^2 + p_tr^2)^(-1/4)     (2)
    V_t/(4 beta_e) P_L' = Q_L - D_m omega - (C_0 + C_1 |omega|) P_L (P_L^2 + p_r^2)^((n-1)/2)  (3), (6), (7)
    J_t omega' = D_m P_L - B_0 omega - B_1 omega |omega| - B_2 omega^3 - T_L                (4), (5), (8)
    theta' = omega
"""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from components.gear_motor import default_parameters as motor_defaults
from components.servovalve import default_parameters as valve_defaults


def with_end(t_eval, b):
    """``t_eval`` ending at ``b`` (the segment's last state starts the next one)."""
    return t_eval if t_eval.size and t_eval[-1] == b else np.append(t_eval, b)


class LoadFlowModel:
    def __init__(self, valve=None, motor=None):
        self.v = valve or valve_defaults()
        self.m = motor or motor_defaults()

    def rhs(self, x, u: float, t_l: float):
        v, m = self.v, self.m
        x_v, w, p_l, _ = x
        sgn = 1.0 if x_v >= 0.0 else -1.0
        d = v.supply_pressure - v.tank_pressure - sgn * p_l
        q_l = v.flow_gain * x_v * d * (d * d + v.transition_pressure ** 2) ** -0.25
        leak = (m.leakage_c0 + m.leakage_c1 * abs(w)) * p_l * (p_l * p_l + m.leakage_reg_pressure ** 2) ** (
            0.5 * (m.leakage_exponent - 1.0))
        friction = m.friction_b0 * w + m.friction_b1 * w * abs(w) + m.friction_b2 * w ** 3
        if m.coulomb_friction:
            friction += m.coulomb_friction * math.tanh(w / m.friction_speed)
        return [(v.current_gain * u - x_v) / v.time_constant,
                (m.displacement * p_l - friction - t_l) / m.rotor_inertia,
                4.0 * m.bulk_modulus / m.volume * (q_l - m.displacement * w - leak),
                w]

    def x0(self):
        return [self.v.initial_spool, self.m.initial_speed, 0.0, 0.0]

    def simulate(self, t_grid, command, torque, breaks=(), x0=None, rtol=1e-10):
        """Radau through ``t_grid`` with ``u = command(t)`` and ``T_L = torque(t)`` (piecewise smooth between
        ``breaks``); returns the states on ``t_grid`` (4 x n)."""
        pts = sorted({float(t_grid[0]), float(t_grid[-1]), *[b for b in breaks if t_grid[0] < b < t_grid[-1]]})
        x = list(self.x0() if x0 is None else x0)
        out = np.full((4, len(t_grid)), np.nan)
        out[:, 0] = x
        for a, b in zip(pts[:-1], pts[1:]):
            mid = 0.5 * (a + b)
            u, tl = command(mid), torque(mid)
            sel = np.nonzero((t_grid > a) & (t_grid <= b))[0]
            sol = solve_ivp(lambda t, y: self.rhs(y, u, tl), (a, b), x, method="Radau", rtol=rtol,
                            atol=[1e-12, 1e-9, 1e-3, 1e-9], t_eval=with_end(t_grid[sel], b))
            assert sol.success, sol.message
            out[:, sel] = sol.y[:, :sel.size]
            x = sol.y[:, -1]
        return out
