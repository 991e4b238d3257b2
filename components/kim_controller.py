"""Digital state feedback with a one-step-ahead estimator -- Kim & Chang (1992), eqs. (17)-(51).

The plant (servovalve + gear motor, eqs. 1-9) is made to look like the
Brunovsky triple integrator (21) ``z1' = z2, z2' = z3, z3' = v`` with
``z1 = omega`` (the measured output), and controlled digitally at ``h = 5 ms``:

* discrete model (29): ``Phi = exp(A h)``, ``Gamma = [h^3/6, h^2/2, h]``, ``H = [1 0 0]``;
* one-step-ahead estimator (31), with the OCR's doubled ``Gamma v`` removed::

      Zhat(k+1) = Phi Zhat(k) + Gamma v(k) + L (y(k) - H Zhat(k))

* state feedback (32) ``v(k) = -K Zhat(k) + N r(k)``, ``N`` for unit DC gain (49);
* ``K`` and ``L`` put the closed-loop and estimator poles at the sampled ITAE
  poles ``exp(s_i h)`` (37), ``s^3 + 1.75 w s^2 + 2.15 w^2 s + w^3``
  (roots ``-0.7081 w``, ``-0.521 w +- 1.068 j w``).

``u(k)`` depends on ``Zhat(k)``, which the estimator produced from ``y(k-1)``:
the controller has no direct feedthrough from the measurement, which is why
the paper can compute it within a sample.

The controller's plant model is the paper's load-port form (states ``omega, P_L, x_v``; eq. 2 by
:meth:`components.servovalve.Servovalve.flow`, eq. 3 with ``V_t/(4 beta_e)``): the two-chamber servovalve and
gear motor equal it exactly while ``p_A + p_B = P_s + P_T`` (see :mod:`components.servovalve`).

Modes (parameter ``mode``):

0. ``feedback_linearization`` -- Model #2: ``v = a(x) + b(x) u`` from the plant
   functions by the chain rule (eqs. 17-20, 26, 51 derived, not transcribed:
   the printed closed forms carry OCR defects), ``x`` recovered from ``Zhat``
   with the known load torque; ``u = (v - a(xhat))/b(xhat)``.  Valid for
   ``P_L < P_s`` (``b`` ~ ``sqrt(P_s - P_L)`` vanishes at ``P_s``); the
   estimated load pressure is clipped below ``P_s``.
1. ``taylor`` -- Model #1: the model linearised at the valve null with the
   constant loss coefficients of Table 1 (``B_m``, ``C_tm``), no load torque;
   ``z = [C; CA; CA^2] x``, ``v = C A^3 x + C A^2 B u``.
2. ``taylor_integral`` -- Model #1 with an integrator of ``r - y``; the
   augmented loop's four poles from the 4th-order ITAE polynomial
   ``s^4 + 2.1 w s^3 + 3.4 w^2 s^2 + 2.7 w^3 s + w^4``; the reference enters
   through the integrator only (all-pole ITAE prototype).
"""
from __future__ import annotations

import functools
import math

import numpy as np

from .controllers import SampledController
from .gear_motor import SPECS as MOTOR_SPECS
from .gear_motor import GearMotor
from .parameters import ParamSpec, ParameterError, ParameterSet, nonnegative, paper_values, positive
from .servovalve import SPECS as VALVE_SPECS
from .servovalve import Servovalve

MODES = ("feedback_linearization", "taylor", "taylor_integral")

#: normalised ITAE characteristic polynomials (Franklin, Powell & Emami-Naeini; eq. 37)
ITAE = {3: (1.0, 1.75, 2.15, 1.0), 4: (1.0, 2.1, 3.4, 2.7, 1.0)}

_SKIP = {"initial_speed", "initial_pressure_a", "initial_pressure_b", "initial_spool", "max_internal_step"}
#: the plant model inside the controller (nominal values; perturb them for robustness studies)
MODEL_SPECS = tuple(ParamSpec("valve_" + s.name, s.unit, "model: " + s.description, s.minimum, s.maximum,
                              s.strict_min) for s in VALVE_SPECS if s.name not in _SKIP) + \
              tuple(ParamSpec("motor_" + s.name, s.unit, "model: " + s.description, s.minimum, s.maximum,
                              s.strict_min) for s in MOTOR_SPECS if s.name not in _SKIP)

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("mode", "1", "0 feedback_linearization (Model #2), 1 taylor (Model #1), 2 taylor_integral", 0.0, 2.0),
    positive("sample_time", "s", "sampling period h"),
    positive("omega_c", "rad/s", "ITAE corner frequency of the closed loop w"),
    positive("omega_e", "rad/s", "ITAE corner frequency of the estimator w_1"),
    nonnegative("saturation", "V", "D/A output limit +-u_max; 0: no limit"),
    nonnegative("load_inertia", "kg.m2", "model: load inertia added to the motor's"),
    nonnegative("taylor_damping", "N.m.s/rad", "Model #1 constant viscous coefficient B_m (Table 1)"),
    nonnegative("taylor_leakage", "m3/(s.Pa)", "Model #1 constant leakage coefficient C_tm (Table 1)"),
) + MODEL_SPECS


def default_parameters(**overrides: float) -> ParameterSet:
    """Kim & Chang controller settings (sec. 5.3) and nominal model (Table 1)."""
    values = paper_values("kim1992", "state_feedback", SPECS[:8])
    valve = paper_values("kim1992", "servovalve", VALVE_SPECS)
    motor = paper_values("kim1992", "gear_motor", MOTOR_SPECS)
    values.update({"valve_" + k: v for k, v in valve.items() if k not in _SKIP})
    values.update({"motor_" + k: v for k, v in motor.items() if k not in _SKIP})
    values.update(overrides)
    return ParameterSet(SPECS, values, owner="controller")


# --- discrete design ------------------------------------------------------------------
def itae_poles(order: int, omega: float) -> np.ndarray:
    """Continuous ITAE poles of the given order for corner frequency ``omega``."""
    return np.roots(ITAE[order]) * omega


def triple_integrator(h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Phi``, ``Gamma``, ``H`` of eq. (29) for the Brunovsky form (21)."""
    phi = np.array([[1.0, h, h * h / 2.0], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gamma = np.array([h ** 3 / 6.0, h * h / 2.0, h])
    return phi, gamma, np.array([1.0, 0.0, 0.0])


def place(a: np.ndarray, b: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """Ackermann's formula: ``k`` with ``eig(a - b k) = poles`` (single input)."""
    n = a.shape[0]
    ctrb = np.column_stack([np.linalg.matrix_power(a, i) @ b for i in range(n)])
    coeffs = np.real(np.poly(poles))
    phi_a = sum(c * np.linalg.matrix_power(a, n - i) for i, c in enumerate(coeffs))
    e_n = np.zeros(n)
    e_n[-1] = 1.0
    return e_n @ np.linalg.solve(ctrb, phi_a)


def sampled_characteristic(omega: float, h: float) -> tuple[float, float, float]:
    """``p1, p2, p3`` of eq. (38) with the sign/factor corrections of the paper's OCR text."""
    e1, e2, wd = math.exp(-0.7081 * omega * h), math.exp(-0.521 * omega * h), 1.068 * omega * h
    p1 = -(e1 + 2.0 * e2 * math.cos(wd))
    p2 = e2 * e2 + 2.0 * e1 * e2 * math.cos(wd)
    p3 = -e1 * e2 * e2
    return p1, p2, p3


def gains_closed_form(omega: float, omega_e: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """``K`` (eqs. 40-42) and ``L`` (eqs. 45-47), as printed once the OCR defects are fixed."""
    p1, p2, p3 = sampled_characteristic(omega, h)
    k1 = (1.0 + p1 + p2 + p3) / h ** 3
    k2 = (2.0 + p1 - p3) / h ** 2
    k3 = (p1 / 3.0 - p2 / 6.0 + p3 / 3.0 + 11.0 / 6.0) / h
    e1, e2, e3 = sampled_characteristic(omega_e, h)
    l1 = e1 + 3.0
    l2 = (3.0 * e1 + e2 - e3 + 5.0) / (2.0 * h)
    l3 = (1.0 + e1 + e2 + e3) / h ** 2
    return np.array([k1, k2, k3]), np.array([l1, l2, l3])


@functools.lru_cache(maxsize=64)
def design(h: float, omega_c: float, omega_e: float, mode: int) -> tuple[np.ndarray, np.ndarray, float, float]:
    """``L, K, k_int, N`` of the sampled design: the estimator gain ``L`` with the ITAE poles of
    ``omega_e``, the state feedback ``K`` with those of ``omega_c`` (mode 2: the integral-augmented
    design, eq. 50ff, with ``k_int``), and the reference gain ``N`` of eq. (49) (mode 0 and 1).

    A pure function of its four numbers, kept for the last 64 designs: a study re-initialises the
    controller thousands of times with the same gains (the arrays are read-only)."""
    phi, gamma, hvec = triple_integrator(h)
    L = place(phi.T, hvec, np.exp(itae_poles(3, omega_e) * h))
    if mode == 2:
        pa = np.zeros((4, 4))
        pa[:3, :3] = phi
        pa[3, :3] = -h * hvec
        pa[3, 3] = 1.0
        ka = place(pa, np.append(gamma, 0.0), np.exp(itae_poles(4, omega_c) * h))
        K, k_int, N = ka[:3], float(ka[3]), 0.0
    else:
        K = place(phi, gamma, np.exp(itae_poles(3, omega_c) * h))
        k_int = 0.0
        m = np.eye(3) - phi + np.outer(gamma, K)
        N = float(1.0 / (hvec @ np.linalg.solve(m, gamma)))   # eq. (49)
    for a in (L, K):
        a.setflags(write=False)
    return L, K, k_int, N


class StateFeedback(SampledController):
    """Kim & Chang digital controller (three modes). Inputs ``r``, ``y`` (speed), ``T_L``."""

    input_names = ("r", "y", "T_L")

    def __init__(self, params: ParameterSet):
        mode = params.mode
        if mode not in (0.0, 1.0, 2.0):
            raise ParameterError(f"controller.mode = {mode:g} is not one of 0 {MODES[0]}, 1 {MODES[1]}, 2 {MODES[2]}")
        super().__init__(params.sample_time)
        self.params = params
        self.mode = int(mode)
        h = params.sample_time
        self.valve = Servovalve(_sub(params, "valve_", VALVE_SPECS, initial_spool=0.0))
        self.motor = GearMotor(_sub(params, "motor_", MOTOR_SPECS, initial_speed=0.0, initial_pressure_a=0.0,
                                    initial_pressure_b=0.0, max_internal_step=1e-4))
        self.j_total = params.motor_rotor_inertia + params.load_inertia
        self.phi, self.gamma, self.hvec = triple_integrator(h)
        self.L, self.K, self.k_int, self.N = design(h, params.omega_c, params.omega_e, self.mode)
        if self.mode in (1, 2):
            self._taylor_model()
        self.reset()

    # --- Model #1 ---------------------------------------------------------------
    def _taylor_model(self) -> None:
        p, m, v = self.params, self.motor, self.valve
        kq = v.c * math.sqrt(v.dp0)             # flow gain at the null, P_L = 0
        j = self.j_total
        a = np.array([[-p.taylor_damping / j, m.dm / j, 0.0],
                      [-m.kp * m.dm, -m.kp * p.taylor_leakage, m.kp * kq],
                      [0.0, 0.0, -1.0 / v.tau]])
        b = np.array([0.0, 0.0, v.kvc / v.tau])
        c = np.array([1.0, 0.0, 0.0])
        self.t_lin = np.vstack([c, c @ a, c @ a @ a])          # z = T x
        self.a_lin = c @ np.linalg.matrix_power(a, 3)           # v = a_lin x + b_lin u
        self.b_lin = float(c @ a @ a @ b)

    # --- Model #2: exact linearisation by the chain rule ----------------------------
    def plant_terms(self, x1: float, x2: float, x3: float, t_l: float) -> dict[str, float]:
        """``z2, z3`` and ``v = a + b u`` of the nonlinear plant at ``x = (omega, P_L, x_v)``."""
        mo, va, j = self.motor, self.valve, self.j_total
        tf = mo.friction(x1)
        tf1 = mo.friction_slope(x1)
        tf2 = mo.friction_curvature(x1)
        leak, dleak_dp = mo.leakage(x1, x2)
        dleak_dw = mo.leakage_speed_slope(x1, x2)
        q, dq_dp, dq_dx = va.flow(x3, x2)
        f1 = (mo.dm * x2 - tf - t_l) / j
        f2 = mo.kp * (q - mo.dm * x1 - leak)
        f3 = -x3 / va.tau
        f1_w, f1_p, f1_ww = -tf1 / j, mo.dm / j, -tf2 / j
        f2_w = mo.kp * (-mo.dm - dleak_dw)
        f2_p = mo.kp * (dq_dp - dleak_dp)
        f2_x = mo.kp * dq_dx
        z3 = f1_w * f1 + f1_p * f2
        dz3_w = f1_ww * f1 + f1_w * f1_w + f1_p * f2_w
        dz3_p = f1_w * f1_p + f1_p * f2_p
        dz3_x = f1_p * f2_x
        a = dz3_w * f1 + dz3_p * f2 + dz3_x * f3
        b = dz3_x * va.kvc / va.tau
        return dict(z2=f1, z3=z3, a=a, b=b)

    def invert(self, z: np.ndarray, t_l: float) -> tuple[float, float, float]:
        """State ``(omega, P_L, x_v)`` from the Brunovsky state ``z`` (inverse of eqs. 17-19)."""
        mo, va, j = self.motor, self.valve, self.j_total
        w = float(z[0])
        p = (j * z[1] + mo.friction(w) + t_l) / mo.dm
        p = min(p, va.dp0 * (1.0 - 1e-6))
        f1_w = -mo.friction_slope(w) / j
        f2 = (z[2] - f1_w * z[1]) * j / mo.dm
        leak, _ = mo.leakage(w, p)
        q = f2 / mo.kp + mo.dm * w + leak
        _, _, dq_dx_pos = va.flow(1.0, p)     # C*g(P_s - P_L): flow per ampere, positive spool
        _, _, dq_dx_neg = va.flow(-1.0, p)    # C*g(P_s + P_L): flow per ampere, negative spool
        x3 = q / dq_dx_pos if q >= 0.0 else q / dq_dx_neg
        return w, p, x3

    # --- sampled controller -----------------------------------------------------------
    def reset(self) -> None:
        # state: Zhat (3), integrator q, last v
        self.state = [0.0, 0.0, 0.0, 0.0, 0.0]
        self.u = 0.0

    def _control(self, inputs: dict[str, float]) -> tuple[float, float]:
        """Command ``u(k)`` and the Brunovsky input ``v(k)`` of eq. (32).

        With the D/A limit the estimator still gets the commanded ``v(k)``, as in eq. (31): feeding it
        the ``v`` the saturated command really produces, ``a + b*u_sat``, was tried and diverges (the
        estimated state leaves the region where ``b`` is well defined and ``a`` explodes).
        """
        zhat = np.array(self.state[:3])
        v = float(-self.K @ zhat - self.k_int * self.state[3] + self.N * inputs["r"])
        t_l = inputs.get("T_L", 0.0)
        if self.mode == 0:
            terms = self.plant_terms(*self.invert(zhat, t_l), t_l)
            a, b = terms["a"], terms["b"]
        else:
            a, b = float(self.a_lin @ np.linalg.solve(self.t_lin, zhat)), self.b_lin
        u = (v - a) / b if b != 0.0 else 0.0
        s = self.params.saturation
        if s > 0.0 and abs(u) > s:
            u = math.copysign(s, u)
        return u, v

    def output(self, inputs: dict[str, float]) -> float:
        return self._control(inputs)[0]

    def update(self, inputs: dict[str, float]) -> None:
        self._estimate(inputs, self._control(inputs)[1])

    def sample(self, inputs: dict[str, float]) -> float:
        """:meth:`output` then :meth:`update` with one evaluation of :meth:`_control` (a pure function of the
        state and the inputs, which both would evaluate: the same floats at half the cost)."""
        self.u, v = self._control(inputs)
        self._estimate(inputs, v)
        return self.u

    def _estimate(self, inputs: dict[str, float], v: float) -> None:
        """The one-step-ahead estimator and the integrator, eq. (31), with ``v(k)`` from :meth:`_control`."""
        zhat = np.array(self.state[:3])
        innovation = inputs["y"] - float(self.hvec @ zhat)
        znext = self.phi @ zhat + self.gamma * v + self.L * innovation
        q = self.state[3] + self.params.sample_time * (inputs["r"] - inputs["y"]) if self.mode == 2 else 0.0
        self.state = [float(znext[0]), float(znext[1]), float(znext[2]), q, v]


def _sub(params: ParameterSet, prefix: str, specs, **extra: float) -> ParameterSet:
    values = {s.name: params[prefix + s.name] for s in specs if prefix + s.name in params}
    values.update(extra)
    return ParameterSet(specs, values, owner=prefix.rstrip("_"))


def ideal_response(controller: StateFeedback, reference: float, t: np.ndarray) -> np.ndarray:
    """Speed the design would give on its own model: the exact triple integrator with zero-order hold.

    This is the best any plant can do under this sampled controller (the estimator then has no error):
    the discrete ITAE design ``det(qI - Phi + Gamma K)``, with ``z1`` evaluated between samples as
    ``z1 + z2 tau + z3 tau^2/2 + v tau^3/6``.  The continuous ITAE prototype (eq. 37) differs from it by
    the effect of sampling a 50 rad/s design every 5 ms (about 6 % of the step at the steepest point).
    """
    h = controller.params.sample_time
    phi, gamma = controller.phi, controller.gamma
    z = np.zeros(3)
    q = 0.0
    out = np.empty_like(np.asarray(t, dtype=float))
    k_max = int(np.ceil(float(np.max(t)) / h)) + 1 if np.size(t) else 0
    idx = 0
    times = np.asarray(t, dtype=float)
    for k in range(k_max):
        v = float(-controller.K @ z - controller.k_int * q + controller.N * reference)
        t0, t1 = k * h, (k + 1) * h
        while idx < times.size and times[idx] < t1 - 1e-12:
            tau = times[idx] - t0
            out[idx] = z[0] + z[1] * tau + z[2] * tau * tau / 2 + v * tau ** 3 / 6
            idx += 1
        q += h * (reference - z[0])
        z = phi @ z + gamma * v
    while idx < times.size:
        out[idx] = z[0]
        idx += 1
    return out
