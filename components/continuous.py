"""Continuous forms of the FMUs: each FMU as states, outputs and derivatives, for one monolithic ODE.

An FMU moves its physics forward between communication points with its inputs held or linearised (the ports
of :mod:`components.interfaces`).  Its *continuous form* is the same physics object seen as a function of
the instant: states ``x`` with ``x0``, outputs ``y = g(t, x, u)`` and derivatives ``x' = f(t, x, u)``,
every one named as the FMU names it.  Couple the forms of a circuit's FMUs through the circuit's connections
and you get the circuit as one ODE with no cut (``scenarios.one_ode``): the limit of the co-simulation as
the communication step goes to zero.

At one instant every port is evaluated where it is received: a valve's outputs are computed at the pressures
connected to its inputs (``p_A_lin = p_A``, ``t_Q = t``), so a receiver reads its port at ``tau = tau_lin``
and at its own state, where the linearised form and the orifice form are the valve's own flow.  Rates
(``dQA_dt``, ``dpA_dt``, ``dvi_dt`` ...) and evaluation times (``t_Q``, ``t_F``) are published as the FMU
would publish them but never change a derivative.

A form declares (class attributes, with the FMU's variable names):

* ``FMU`` -- the FMU it is the form of (``components/adapters/<FMU>.py``);
* ``STATES``, ``ATOL`` -- state names and the absolute tolerances of the reference integration;
* ``DERIVATIVE_INPUTS`` -- the inputs ``derivatives(t, x, u)`` reads, ``u`` a tuple in that order;
* :meth:`groups` -- the outputs in groups ``(outputs, inputs, fn)``, ``fn(t, x, u)`` with ``u`` the values of
  the group's ``inputs`` (its direct feedthrough; a group with no inputs depends on the state alone), or
  ``(outputs, (), None, states)`` for outputs that are states; ``kind="constant"`` for outputs that depend
  on nothing (computed once), ``kind="held"`` for a sampled controller's outputs (after each sample);
* :meth:`events` -- instants at which its equations switch (a load profile);
* sampled controllers: ``SAMPLE_INPUTS``, ``sample_time``, :meth:`sample` (take a sample at ``t``) and the
  held outputs as a group without inputs.

Why here and not in ``scenarios``: a form is written against one FMU's variables and physics, like its
adapter, and changes with it; the assembly into one ODE (``scenarios.one_ode``) knows no FMU.
"""
from __future__ import annotations

import math
from typing import Callable, NamedTuple

from .controllers import PID
from .cylinder import DoubleActingCylinder
from .gear_motor import GearMotor
from .interfaces import FlowPort, RotationalLoadPort, TranslationalLoadPort
from .kim_controller import StateFeedback
from .loads import RotationalLoad, TranslationalLoad
from .parameters import ParameterSet
from .pressure_valve import ProportionalPressureValve
from .servovalve import SQRT2, Servovalve
from .sources import SPECS as SOURCE_SPECS
from .sources import KINDS, from_parameters, rate_from_parameters


class Group(NamedTuple):
    """Outputs computed together from the state and (direct feedthrough) the listed inputs, by
    ``fn(t, x, u)``; or, ``fn`` None, outputs that are states: ``x[states[k]]`` (read with no call).
    ``kind``: ``"constant"`` -- depends on nothing, computed once; ``"held"`` -- a sampled controller's
    outputs, recomputed after each sample only."""

    outputs: tuple[str, ...]
    inputs: tuple[str, ...]
    fn: Callable | None
    states: tuple[int, ...] = ()
    kind: str = ""

    def values(self, t: float, x, u) -> tuple:
        """The group's outputs at ``(t, x)`` with input values ``u``."""
        return tuple(self.fn(t, x, u)) if self.fn is not None else tuple(x[i] for i in self.states)


class ContinuousForm:
    """Base: no state, no outputs, no events."""

    FMU = ""
    STATES: tuple[str, ...] = ()
    ATOL: tuple[float, ...] = ()
    DERIVATIVE_INPUTS: tuple[str, ...] = ()
    SAMPLE_INPUTS: tuple[str, ...] = ()
    #: sampling period of a sampled controller [s], None: continuous
    sample_time: float | None = None

    def __init__(self, params: ParameterSet):
        self.params = params

    def x0(self) -> list[float]:
        return []

    def groups(self) -> list[Group]:
        return []

    def derivatives(self, t: float, x, u) -> list[float]:
        return []

    def events(self) -> list[float]:
        return []

    def sample(self, t: float, inputs: dict[str, float]) -> None:  # pragma: no cover - controllers override
        raise NotImplementedError


def _flow_port(p, q, dq_dp, p_lin, k_s, k_t, p_s, p_t, p_tr, orifice) -> FlowPort:
    """A port as its receiver, at pressure ``p``, builds it from its inputs at the instant it was evaluated
    (rates 0: they multiply ``tau - tau_lin = 0``).  Received at its own operating point (``p = p_lin``, the
    valve's pressure input connected to this pressure) the value ``q`` is the flow there in either form, and
    the port is taken as that value alone (no slope, linear form: exactly ``q``, and cheaper); elsewhere as
    the receiver's FMU takes it, the orifice form if published, else ``q + dq/dp (p - p_lin)``."""
    if p == p_lin:
        return FlowPort(q, 0.0, p_lin)
    return FlowPort(q, dq_dp, p_lin, 0.0, 0.0, k_s, 0.0, p_s, k_t, 0.0, p_t, p_tr, orifice)


# --- Cho (2001) ---------------------------------------------------------------------------------------
class ProportionalValveForm(ContinuousForm):
    """Spool ``(x_s, v_s)`` of eq. (2.12); flows of eqs. (2.1)-(2.4) at the connected ``p_A, p_B``."""

    FMU = "ProportionalValve"
    STATES = ("x_s", "v_s")
    ATOL = (1e-12, 1e-9)
    DERIVATIVE_INPUTS = ("v_i", "p_A", "p_B")

    def __init__(self, params):
        super().__init__(params)
        self.physics = ProportionalPressureValve(params)

    def x0(self):
        return [0.0, 0.0]

    def groups(self):
        ph = self.physics
        k, under = ph.k_orifice, ph.u
        shared = (ph.ps, ph.pt, ph.p_tr, 1.0)

        def flows(t, x, u):
            x_s, v_s = x[0], x[1]
            p_a, p_b = u
            f = ph.flows(x_s, p_a, p_b)
            return (f.q_a, f.q_b, f.dq_a_dp_a, f.dq_b_dp_b, p_a, p_b, f.dq_a_dx * v_s, f.dq_b_dx * v_s,
                    0.5 * (f.q_a - f.q_b), t)

        def edges(t, x, u):          # the orifice form of ProportionalPressureValve.ports
            x_s, v_s = x[0], x[1]
            plus, minus, rate = k * (under + x_s), k * (under - x_s), k * v_s
            return plus, rate, minus, -rate, minus, -rate, plus, rate

        return [Group(("x_s", "v_s"), (), None, (0, 1)),
                Group(("Q_A", "Q_B", "dQA_dpA", "dQB_dpB", "p_A_lin", "p_B_lin", "dQA_dt", "dQB_dt", "Q_L", "t_Q"),
                      ("p_A", "p_B"), flows),
                Group(("kSA", "dkSA_dt", "kTA", "dkTA_dt", "kSB", "dkSB_dt", "kTB", "dkTB_dt"), (), edges),
                Group(("pS", "pT", "p_tr", "orifice"), (), lambda t, x, u: shared, kind="constant")]

    def derivatives(self, t, x, u):
        v_i, p_a, p_b = u
        return self.physics.spool_rhs((x[0], x[1]), v_i, p_a, p_b)


_CHAMBER_PORT_INPUTS = ("Q_A", "Q_B", "dQA_dpA", "dQB_dpB", "p_A_lin", "p_B_lin",
                        "kSA", "kTA", "kSB", "kTB", "pS", "pT", "p_tr", "orifice")


class CylinderForm(ContinuousForm):
    """Chambers and piston ``(p~_A, p~_B, y, v)``: ``DoubleActingCylinder.rhs`` with the ports its adapter
    builds from its inputs, read at the instant they were evaluated."""

    FMU = "Cylinder"
    STATES = ("p_A", "p_B", "y", "v")          # liquid pressures (components.cylinder)
    ATOL = (1.0, 1.0, 1e-12, 1e-9)
    DERIVATIVE_INPUTS = _CHAMBER_PORT_INPUTS + ("F_load", "k_load", "b_load", "m_load", "y_lin", "v_lin")

    def __init__(self, params):
        super().__init__(params)
        self.physics = DoubleActingCylinder(params)

    def x0(self):
        return [float(c) for c in self.physics.initial_state()]

    def _ports(self, x, u):
        (qa, qb, sa, sb, pla, plb, ksa, kta, ksb, ktb, ps, pt, ptr, orf, fl, kl, bl, ml, yl, vl) = u
        pa, pb = self.physics.pressures(x)
        return (_flow_port(pa, qa, sa, pla, ksa, kta, ps, pt, ptr, orf),
                _flow_port(pb, qb, sb, plb, ksb, ktb, ps, pt, ptr, orf), TranslationalLoadPort(fl, kl, bl, ml, yl, vl))

    def groups(self):
        ph = self.physics

        def pressures(t, x, u):
            pa, pb = ph.pressures(x)
            return pa, pb, pa - pb

        def force(t, x, u):
            return (ph.actuator_force(x),)

        def cavities(t, x, u):
            return ph.cavity_volumes(x)

        def rates(t, x, u):
            return ph.pressure_rates(x, 0.0, *self._ports(x, u))

        return [Group(("p_A", "p_B", "p_L"), (), pressures), Group(("y", "v"), (), None, (2, 3)),
                Group(("F",), (), force),
                Group(("V_cav_A", "V_cav_B"), (), cavities), Group(("dpA_dt", "dpB_dt"), self.DERIVATIVE_INPUTS, rates)]

    def derivatives(self, t, x, u):
        f, _ = self.physics.rhs(x, 0.0, *self._ports(x, u))
        return f[:4]


class TranslationalLoadForm(ContinuousForm):
    """Algebraic: ``F_load = k_L (y - y_0) + b_L v + F_ext`` at the connected motion."""

    FMU = "TranslationalLoad"

    def __init__(self, params):
        super().__init__(params)
        self.physics = TranslationalLoad(params)

    def groups(self):
        ph = self.physics
        k, b, m = ph.k, ph.b, ph.m

        def port(t, x, u):
            y, v, f_ext, rate = u
            return ph.force(y, v, f_ext), y, v, rate, t

        return [Group(("F_load", "y_lin", "v_lin", "dF_dt", "t_F"), ("y", "v", "F_ext", "dFext_dt"), port),
                Group(("k_load", "b_load", "m_load"), (), lambda t, x, u: (k, b, m), kind="constant")]


# --- Kim & Chang (1992) ------------------------------------------------------------------------------
class ServovalveForm(ContinuousForm):
    """Spool ``x_v`` of eq. (1); work-port flows ``Q_A, Q_B`` at the connected ``p_A, p_B``
    (:meth:`Servovalve.ports`: the per-chamber orifice form whose symmetric case is eq. 2)."""

    FMU = "Servovalve"
    STATES = ("x_v",)
    ATOL = (1e-10,)
    DERIVATIVE_INPUTS = ("u",)

    def __init__(self, params):
        super().__init__(params)
        self.physics = Servovalve(params)

    def x0(self):
        return [self.params.initial_spool]

    def groups(self):
        ph = self.physics
        ke = SQRT2 * ph.c
        shared = (ph.ps, ph.pt, ph.p_tr_edge, 1.0)

        def flows(t, x, u):
            qa, qb = ph.ports(x[0], u[0], u[1], u[2])
            return (qa.q, qb.q, qa.dq_dp, qb.dq_dp, qa.p_lin, qb.p_lin, qa.dq_dt, qb.dq_dt,
                    0.5 * (qa.q - qb.q), t)

        def edges(t, x, u):              # the orifice form of Servovalve.ports
            k, dk = ke * x[0], ke * ph.spool_rate(x[0], u[0])
            return k, dk, -k, -dk, -k, -dk, k, dk

        return [Group(("x_v",), (), None, (0,)),
                Group(("Q_A", "Q_B", "dQA_dpA", "dQB_dpB", "p_A_lin", "p_B_lin", "dQA_dt", "dQB_dt", "Q_L", "t_Q"),
                      ("u", "p_A", "p_B"), flows),
                Group(("kSA", "dkSA_dt", "kTA", "dkTA_dt", "kSB", "dkSB_dt", "kTB", "dkTB_dt"), ("u",), edges),
                Group(("pS", "pT", "p_tr", "orifice"), (), lambda t, x, u: shared, kind="constant")]

    def derivatives(self, t, x, u):
        return (self.physics.spool_rate(x[0], u[0]),)


class GearMotorForm(ContinuousForm):
    """Shaft and chambers ``(omega, p_A, p_B, theta)``: ``GearMotor.rhs`` with the ports and load its adapter
    builds from its inputs, read at the instant they were evaluated."""

    FMU = "GearMotor"
    STATES = ("omega", "p_A", "p_B", "theta")
    ATOL = (1e-7, 1e-1, 1e-1, 1e-7)
    DERIVATIVE_INPUTS = _CHAMBER_PORT_INPUTS + ("T_L", "b_load", "J_load", "omega_lin")

    def __init__(self, params):
        super().__init__(params)
        self.physics = GearMotor(params)

    def x0(self):
        return [float(c) for c in self.physics.initial_state()]

    def _ports(self, x, u):
        (qa, qb, sa, sb, pla, plb, ksa, kta, ksb, ktb, ps, pt, ptr, orf, t_l, b_l, j_l, w_lin) = u
        return (_flow_port(x[1], qa, sa, pla, ksa, kta, ps, pt, ptr, orf),
                _flow_port(x[2], qb, sb, plb, ksb, ktb, ps, pt, ptr, orf), RotationalLoadPort(t_l, b_l, j_l, w_lin))

    def groups(self):
        ph = self.physics
        dm = ph.dm

        def load_pressure(t, x, u):
            p_l = x[1] - x[2]
            return p_l, dm * p_l

        def rates(t, x, u):
            return ph.pressure_rates(x, 0.0, *self._ports(x, u))

        return [Group(("omega", "p_A", "p_B", "theta"), (), None, (0, 1, 2, 3)),
                Group(("p_L", "torque"), (), load_pressure),
                Group(("dpA_dt", "dpB_dt"), self.DERIVATIVE_INPUTS, rates)]

    def derivatives(self, t, x, u):
        return self.physics.rhs(x, 0.0, *self._ports(x, u))


class RotationalLoadForm(ContinuousForm):
    """Algebraic: ``T_L = T_profile(t) + T_ext + b_L omega``; the profile switches at ``step_on, step_off``."""

    FMU = "RotationalLoad"

    def __init__(self, params):
        super().__init__(params)
        self.physics = RotationalLoad(params)

    def groups(self):
        ph = self.physics

        b, j = ph.b, ph.j

        def port(t, x, u):                # RotationalLoad.port, field by field
            omega, t_ext = u
            return ph.torque(t, omega, t_ext), omega

        return [Group(("T_L", "omega_lin"), ("omega", "T_ext"), port),
                Group(("b_load", "J_load"), (), lambda t, x, u: (b, j), kind="constant")]

    def events(self):
        return [self.params.step_on, self.params.step_off]


# --- controllers and sources ----------------------------------------------------------------------------
class _SampledForm(ContinuousForm):
    """A sampled controller: inputs read at ``t_k = t_0 + k T_s``, outputs held in between."""

    PHYSICS = None

    def __init__(self, params):
        super().__init__(params)
        self.physics = self.PHYSICS(params)
        self.sample_time = self.physics.clock.ts

    def sample(self, t, inputs):
        self.physics.sample(inputs)


class PIDControllerForm(_SampledForm):
    """Digital PID (Cho eqs. 3.6/3.7): ``u`` and ``e`` held from the last sample."""

    FMU = "PIDController"
    PHYSICS = PID
    SAMPLE_INPUTS = ("r", "y")

    def groups(self):
        ph = self.physics
        return [Group(("u", "e"), (), lambda t, x, u: (ph.u, ph.state[2]), kind="held")]


class StateFeedbackControllerForm(_SampledForm):
    """Kim & Chang digital state feedback: ``u``, ``v`` and the estimate held from the last sample."""

    FMU = "StateFeedbackController"
    PHYSICS = StateFeedback
    SAMPLE_INPUTS = ("r", "y", "T_L")

    def groups(self):
        ph = self.physics

        def held(t, x, u):
            st = ph.state
            return ph.u, st[4], st[0], st[1], st[2]

        return [Group(("u", "v", "z1_hat", "z2_hat", "z3_hat"), (), held, kind="held")]


class SignalSourceForm(ContinuousForm):
    """Algebraic: ``y(t)`` and ``dy/dt(t)`` of :mod:`components.sources`; switches at its step/ramp times."""

    FMU = "SignalSource"

    def __init__(self, params):
        super().__init__(params)
        self.signal, self.rate = from_parameters(params), rate_from_parameters(params)

    def groups(self):
        y, dy = self.signal, self.rate
        return [Group(("y", "dy_dt"), (), lambda t, x, u: (y(t), dy(t)))]

    def events(self):
        return signal_events(KINDS[int(self.params.kind)], {s.name: self.params[s.name] for s in SOURCE_SPECS})


def signal_events(kind: str, args: dict) -> list[float]:
    """Instants at which a signal of :mod:`components.sources` (or a table) jumps or bends."""
    keys = {"step": ("time",), "ramp": ("start", "stop"), "sine": ("start",), "step_or_sine": ("time",)}.get(kind, ())
    out = [float(args[k]) for k in keys if k in args and math.isfinite(float(args[k]))]
    if kind == "table":
        out += [float(v) for v in args.get("times", ())]
    return out


#: FMU name -> its continuous form
FORMS: dict[str, type[ContinuousForm]] = {cls.FMU: cls for cls in (
    ProportionalValveForm, CylinderForm, TranslationalLoadForm, ServovalveForm, GearMotorForm, RotationalLoadForm,
    PIDControllerForm, StateFeedbackControllerForm, SignalSourceForm)}
