"""The FMUs and their ports: one table, importable without pythonfmu.

Every FMU of the project is described here once: its role in a circuit, its inputs and outputs (name,
unit, description, start value, limits) and its **ports**, the named groups of variables a user connects
with one connection (``servovalve.A -> cylinder.A``).  Everything else is derived from this table: the
adapters' variable tables (:mod:`components.adapters`), the master's interface-Jacobian inputs and rate
companions (:func:`jacobian_inputs`, :func:`rate_input`), the expansion of a circuit's port connections into
variable connections and SSD files (:mod:`scenarios.circuit`), and the generated documentation.

Port kinds and their sign conventions (see also :mod:`components.interfaces`)
-----------------------------------------------------------------------------
``hydraulic``
    A work port of a valve (side ``valve``) connected to a chamber of an actuator (side ``chamber``).  The
    valve publishes the flow *into* the chamber linearised at ``p_lin`` with its slope and rate, the time it
    was evaluated (``t_Q``) and the metering edges of the orifice form (with the supply, tank and transition
    pressures and the ``orifice`` flag, shared by both work ports of one valve); the chamber publishes its
    pressure (gauge, Pa) and that pressure's rate.  Flows are positive into the chamber.
``translational``
    A rod (side ``actuator``: a cylinder's piston) rigidly attached to a load (side ``load``).  The actuator
    publishes position and velocity (positive extending); the load its force (positive opposing
    extension), stiffness, damping, mass, operating point, rate and evaluation time ``t_F``.
``rotational``
    A shaft (side ``actuator``: a motor) attached to a rotational load (side ``load``): speed out, torque
    (positive opposing rotation), damping, inertia and operating point back.
``signal``
    One value (side ``out`` or ``in``), with an optional rate (``d<value>_dt``) that a receiver with a rate
    input integrates instead of holding the value over a step.

Each member of a port has a **role** and a **category**: ``value`` (the quantity itself), ``point`` (where
a linearisation was taken), ``slope`` (an interface Jacobian), ``rate`` (a time derivative over the step),
``time`` (when the value was evaluated) or ``edge`` (the orifice form of a valve's metering edges).  A host
that connects only the ``value`` members gets plain zero-order-hold exchange (``coupling = "zoh"``): the
FMUs' inputs of the other categories then keep their start values (slopes 0, ``orifice`` 0), which the
receivers read as "no interface information" -- valid, but it needs much smaller steps
(docs/ports.md states what it costs).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import NamedTuple


class Var(NamedTuple):
    """An input or output of an FMU."""

    name: str
    unit: str
    description: str
    start: float = 0.0
    minimum: float | None = None
    maximum: float | None = None


#: member categories; a member of a category other than ``value`` and ``point`` carries interface information
#: that plain zero-order-hold exchange leaves out
CATEGORIES = ("value", "point", "slope", "rate", "time", "edge")
JACOBIAN_CATEGORIES = frozenset({"slope", "rate", "time", "edge"})


@dataclass(frozen=True)
class Role:
    """One member of a port kind: which side publishes it, its category, and whether a connection needs it."""

    name: str
    source: str          #: the side that publishes it (the other side reads it)
    category: str
    required: bool = False   #: both sides must have it (else the member is connected where both have it)
    description: str = ""


@dataclass(frozen=True)
class PortKind:
    name: str
    sides: tuple[str, str]
    roles: tuple[Role, ...]
    description: str

    def role(self, name: str) -> Role:
        for r in self.roles:
            if r.name == name:
                return r
        raise KeyError(f"port kind {self.name} has no role {name!r}")


_V, _C = "valve", "chamber"
HYDRAULIC = PortKind("hydraulic", (_V, _C), (
    Role("flow", _V, "value", True, "flow into the chamber at the linearisation pressure"),
    Role("flow_slope", _V, "slope", False, "dQ/dp at the linearisation pressure"),
    Role("flow_point", _V, "point", False, "chamber pressure at which the flow was evaluated"),
    Role("flow_rate", _V, "rate", False, "rate of the flow from the spool motion"),
    Role("flow_time", _V, "time", False, "time at which the flow was evaluated"),
    Role("supply_edge", _V, "edge", False, "orifice form: supply-edge coefficient"),
    Role("supply_edge_rate", _V, "edge", False, "orifice form: its rate"),
    Role("tank_edge", _V, "edge", False, "orifice form: tank-edge coefficient"),
    Role("tank_edge_rate", _V, "edge", False, "orifice form: its rate"),
    Role("supply_pressure", _V, "edge", False, "orifice form: pressure behind the supply edge"),
    Role("tank_pressure", _V, "edge", False, "orifice form: pressure behind the tank edge"),
    Role("transition_pressure", _V, "edge", False, "orifice form: transition pressure of the orifice law"),
    Role("orifice", _V, "edge", False, "orifice form published (1) or not (0)"),
    Role("pressure", _C, "value", True, "chamber pressure (gauge)"),
    Role("pressure_rate", _C, "rate", False, "rate of the chamber pressure (for a spool with pressure feedback)"),
), "valve work port <-> actuator chamber")

_A, _L = "actuator", "load"
TRANSLATIONAL = PortKind("translational", (_A, _L), (
    Role("position", _A, "value", True, "rod position, positive extending"),
    Role("velocity", _A, "value", True, "rod velocity"),
    Role("force", _L, "value", True, "load force on the rod, positive opposing extension"),
    Role("stiffness", _L, "slope", False, "dF/dy"),
    Role("damping", _L, "slope", False, "dF/dv"),
    Role("mass", _L, "value", False, "mass moving with the rod"),
    Role("position_point", _L, "point", False, "position at which the force was evaluated"),
    Role("velocity_point", _L, "point", False, "velocity at which the force was evaluated"),
    Role("force_rate", _L, "rate", False, "rate of the force at fixed motion"),
    Role("force_time", _L, "time", False, "time at which the force was evaluated"),
), "actuator rod <-> translational load")

ROTATIONAL = PortKind("rotational", (_A, _L), (
    Role("speed", _A, "value", True, "shaft speed"),
    Role("torque", _L, "value", True, "load torque, positive opposing rotation"),
    Role("damping", _L, "slope", False, "dT/domega"),
    Role("inertia", _L, "value", False, "inertia turning with the shaft"),
    Role("speed_point", _L, "point", False, "speed at which the torque was evaluated"),
), "motor shaft <-> rotational load")

SIGNAL = PortKind("signal", ("out", "in"), (
    Role("value", "out", "value", True, "the signal"),
    Role("rate", "out", "rate", False, "its rate over the step (0 or not connected: held)"),
), "signal output -> signal input")

PORT_KINDS = {k.name: k for k in (HYDRAULIC, TRANSLATIONAL, ROTATIONAL, SIGNAL)}


@dataclass(frozen=True)
class Port:
    """A named group of an FMU's variables, connected with one connection."""

    name: str
    kind: str
    side: str
    members: tuple[tuple[str, str], ...]   #: (role, variable)
    description: str = ""
    #: a circuit may leave it unconnected (a free rod or shaft, an external force nobody applies); a
    #: hydraulic port left open is an error, a required signal input must be connected or given a signal
    optional: bool = True

    def variable(self, role: str) -> str | None:
        for r, v in self.members:
            if r == role:
                return v
        return None

    @property
    def port_kind(self) -> PortKind:
        return PORT_KINDS[self.kind]


@dataclass(frozen=True)
class FmuSpec:
    name: str
    role: str                       #: valve, actuator, load, controller or source (decides the step order)
    description: str
    inputs: tuple[Var, ...]
    outputs: tuple[Var, ...]
    ports: tuple[Port, ...] = field(default_factory=tuple)
    #: (parameter file, section) that supplies the parameters' start values (components/params/<file>.toml)
    defaults: tuple[str, str] = ("", "")
    #: ``module:NAME`` of the parameter specifications (imported on demand by :meth:`parameter_specs`)
    specs_path: str = ""

    def parameter_specs(self):
        """The FMU's :class:`~components.parameters.ParamSpec` tuple (from its physics module)."""
        import importlib

        if not self.specs_path:
            return ()
        module, _, attr = self.specs_path.partition(":")
        return getattr(importlib.import_module(module), attr)

    def port(self, name: str) -> Port | None:
        for p in self.ports:
            if p.name == name:
                return p
        return None

    def var(self, name: str) -> tuple[str, Var] | None:
        """``(causality, Var)`` of input or output ``name``, else None."""
        for causality, group in (("input", self.inputs), ("output", self.outputs)):
            for v in group:
                if v.name == name:
                    return causality, v
        return None


# --- the variables of the orifice form (valves publish, actuators read) --------------------------------------
_EDGE = (("kS", "m3/(s.Pa0.5)", "orifice form: supply-edge coefficient C_d A sqrt(2/rho) (<= 0: closed)"),
         ("dkS_dt", "m3/(s2.Pa0.5)", "orifice form: rate of kS from the spool motion"),
         ("kT", "m3/(s.Pa0.5)", "orifice form: tank-edge coefficient (<= 0: closed)"),
         ("dkT_dt", "m3/(s2.Pa0.5)", "orifice form: rate of kT from the spool motion"))
_SHARED = (("pS", "Pa", "orifice form: pressure behind the supply edges (gauge)"),
           ("pT", "Pa", "orifice form: pressure behind the tank edges (gauge)"),
           ("p_tr", "Pa", "orifice form: transition pressure of the orifice law"),
           ("orifice", "1", "1: Q = [kS]+ g(pS - p) - [kT]+ g(p - pT) is published; 0: use the linear form"))


#: members an actuator's two chambers share (one variable each, not one per port): both chambers must be fed
#: by the same valve
SHARED_PORT_MEMBERS = ("t_Q",) + tuple(n for n, _, _ in _SHARED)


def _orifice_vars(receiving: bool) -> tuple[Var, ...]:
    out = [Var(f"{n}{s}" if n[0] == "k" else f"dk{n[2]}{s}_dt", u, d) for s in ("A", "B") for n, u, d in _EDGE]
    for n, u, d in _SHARED:
        out.append(Var(n, u, d, 1.0, 1e-300) if (n == "p_tr" and receiving) else Var(n, u, d))
    return tuple(out)


#: the orifice-form outputs of a valve with two work ports (and the inputs of an actuator with two chambers)
CHAMBER_ORIFICE_OUTPUTS = _orifice_vars(receiving=False)
CHAMBER_ORIFICE_INPUTS = _orifice_vars(receiving=True)


def _work_members(x: str, pressure_rate: bool = True) -> tuple[tuple[str, str], ...]:
    """Members of work port ``x`` (A or B): the same variable names on the valve and the chamber side."""
    m = [("flow", f"Q_{x}"), ("flow_slope", f"dQ{x}_dp{x}"), ("flow_point", f"p_{x}_lin"),
         ("flow_rate", f"dQ{x}_dt"), ("flow_time", "t_Q"),
         ("supply_edge", f"kS{x}"), ("supply_edge_rate", f"dkS{x}_dt"), ("tank_edge", f"kT{x}"),
         ("tank_edge_rate", f"dkT{x}_dt"), ("supply_pressure", "pS"), ("tank_pressure", "pT"),
         ("transition_pressure", "p_tr"), ("orifice", "orifice"), ("pressure", f"p_{x}")]
    if pressure_rate:
        m.append(("pressure_rate", f"dp{x}_dt"))
    return tuple(m)


def _work_ports(side: str, pressure_rate: bool = True) -> tuple[Port, ...]:
    what = "work port {x}: flow to and pressure from chamber {x}" if side == _V else \
        "chamber {x}: flow from a valve's work port, pressure back"
    return tuple(Port(x, "hydraulic", side, _work_members(x, pressure_rate), what.format(x=x), optional=False)
                 for x in ("A", "B"))


def _signal_in(name: str, rate: str | None = None, description: str = "", optional: bool = True) -> Port:
    members = (("value", name),) + ((("rate", rate),) if rate else ())
    return Port(name, "signal", "in", members, description, optional)


def _signal_out(name: str, rate: str | None = None, description: str = "") -> Port:
    members = (("value", name),) + ((("rate", rate),) if rate else ())
    return Port(name, "signal", "out", members, description)


_ROD_MEMBERS = (("position", "y"), ("velocity", "v"), ("force", "F_load"), ("stiffness", "k_load"),
                ("damping", "b_load"), ("mass", "m_load"), ("position_point", "y_lin"),
                ("velocity_point", "v_lin"), ("force_rate", "dF_dt"), ("force_time", "t_F"))
_SHAFT_MEMBERS = (("speed", "omega"), ("torque", "T_L"), ("damping", "b_load"), ("inertia", "J_load"),
                  ("speed_point", "omega_lin"))

# --- the nine FMUs -------------------------------------------------------------------------------------------
_WORK_FLOWS_OUT = (
    Var("Q_A", "m3/s", "net flow into chamber A at p_A_lin"),
    Var("Q_B", "m3/s", "net flow into chamber B at p_B_lin"),
    Var("dQA_dpA", "m3/(s.Pa)", "slope dQ_A/dp_A (interface Jacobian)"),
    Var("dQB_dpB", "m3/(s.Pa)", "slope dQ_B/dp_B (interface Jacobian)"),
    Var("p_A_lin", "Pa", "chamber-A pressure at which Q_A was evaluated"),
    Var("p_B_lin", "Pa", "chamber-B pressure at which Q_B was evaluated"),
    Var("dQA_dt", "m3/s2", "rate of change of Q_A from the spool motion"),
    Var("dQB_dt", "m3/s2", "rate of change of Q_B from the spool motion"),
)
_WORK_FLOWS_IN = (
    Var("Q_A", "m3/s", "flow into chamber A at p_A_lin"),
    Var("Q_B", "m3/s", "flow into chamber B at p_B_lin"),
    Var("dQA_dpA", "m3/(s.Pa)", "supply slope dQ_A/dp_A (0: plain exchange)"),
    Var("dQB_dpB", "m3/(s.Pa)", "supply slope dQ_B/dp_B (0: plain exchange)"),
    Var("p_A_lin", "Pa", "pressure at which Q_A was evaluated"),
    Var("p_B_lin", "Pa", "pressure at which Q_B was evaluated"),
    Var("dQA_dt", "m3/s2", "rate of change of Q_A"),
    Var("dQB_dt", "m3/s2", "rate of change of Q_B"),
    Var("t_Q", "s", "time at which Q_A, Q_B were evaluated (not connected, or at most the step start: at the "
                    "step start)"),
)

PROPORTIONAL_VALVE = FmuSpec(
    "ProportionalValve", "valve",
    "Proportional pressure control valve with reaction pin and four underlapped throttles (Cho 2001)",
    inputs=(
        Var("v_i", "V", "solenoid command voltage"),
        Var("p_A", "Pa", "pressure of chamber A (cylinder side 1)"),
        Var("p_B", "Pa", "pressure of chamber B (cylinder side 2)"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A (0: pressures held over the step)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B (0: pressures held over the step)"),
        Var("dvi_dt", "V/s", "rate of change of v_i over the step (0: command held, as from a sampled controller)"),
    ),
    outputs=(
        Var("x_s", "m", "spool position"),
        Var("v_s", "m/s", "spool velocity"),
        *_WORK_FLOWS_OUT,
        Var("Q_L", "m3/s", "load flow (Q_A - Q_B)/2, eq. 2.7"),
        Var("t_Q", "s", "time at which Q_A and Q_B were evaluated (end of the valve's last step)"),
        *CHAMBER_ORIFICE_OUTPUTS,
    ),
    ports=(*_work_ports(_V), _signal_in("v_i", "dvi_dt", "solenoid command", optional=False),
           _signal_out("x_s"), _signal_out("v_s"), _signal_out("Q_L")),
    defaults=("cho2001", "pressure_valve"), specs_path="components.pressure_valve:SPECS",
)

SERVOVALVE = FmuSpec(
    "Servovalve", "valve",
    "Servovalve: first-order spool behind a VCCS, symmetric 4-way critical-centre orifice flow to work ports A "
    "and B (Kim & Chang 1992)",
    inputs=(
        Var("u", "V", "command voltage to the VCCS"),
        Var("du_dt", "V/s", "rate of change of u over the step (0: command held, as from a sampled controller)"),
        Var("p_A", "Pa", "pressure at work port A (actuator chamber A)"),
        Var("p_B", "Pa", "pressure at work port B (actuator chamber B)"),
    ),
    outputs=(
        Var("x_v", "A", "spool position as equivalent torque-motor current (x3 = x_v/K_v of the paper)"),
        Var("Q_A", "m3/s", "net flow into port A at p_A_lin"),
        Var("Q_B", "m3/s", "net flow into port B at p_B_lin"),
        Var("dQA_dpA", "m3/(s.Pa)", "slope dQ_A/dp_A (interface Jacobian)"),
        Var("dQB_dpB", "m3/(s.Pa)", "slope dQ_B/dp_B (interface Jacobian)"),
        Var("p_A_lin", "Pa", "port-A pressure at which Q_A was evaluated"),
        Var("p_B_lin", "Pa", "port-B pressure at which Q_B was evaluated"),
        Var("dQA_dt", "m3/s2", "rate of change of Q_A from the spool motion"),
        Var("dQB_dt", "m3/s2", "rate of change of Q_B from the spool motion"),
        Var("Q_L", "m3/s", "load flow (Q_A - Q_B)/2 (eq. 2 when p_A + p_B = P_s + P_T)"),
        Var("t_Q", "s", "time at which Q_A and Q_B were evaluated (end of the valve's last step)"),
        *CHAMBER_ORIFICE_OUTPUTS,
    ),
    ports=(*_work_ports(_V, pressure_rate=False), _signal_in("u", "du_dt", "VCCS command", optional=False),
           _signal_out("x_v"), _signal_out("Q_L")),
    defaults=("kim1992", "servovalve"), specs_path="components.servovalve:SPECS",
)

CYLINDER = FmuSpec(
    "Cylinder", "actuator",
    "Double-acting cylinder: two compressible chambers, piston with friction and end stops (Cho 2001)",
    inputs=(
        *_WORK_FLOWS_IN,
        *CHAMBER_ORIFICE_INPUTS,
        Var("F_load", "N", "load force on the piston at (y_lin, v_lin), positive opposing extension"),
        Var("k_load", "N/m", "load stiffness dF/dy"),
        Var("b_load", "N.s/m", "load damping dF/dv"),
        Var("m_load", "kg", "load mass moving with the piston", 0.0, 0.0),
        Var("y_lin", "m", "position at which F_load was evaluated"),
        Var("v_lin", "m/s", "velocity at which F_load was evaluated"),
        Var("dF_dt", "N/s", "rate of F_load at fixed motion over the step (0: held)"),
        Var("t_F", "s", "time at which F_load was evaluated (not connected, or at most the step start: at the "
                        "step start)"),
    ),
    outputs=(
        Var("p_A", "Pa", "chamber-A pressure (gauge)"),
        Var("p_B", "Pa", "chamber-B pressure (gauge)"),
        Var("p_L", "Pa", "load pressure p_A - p_B"),
        Var("y", "m", "piston position"),
        Var("v", "m/s", "piston velocity"),
        Var("F", "N", "actuator force A_A p_A - A_B p_B - F_friction (eq. 3.3)"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A at the end of the step (for the valve's spool)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B at the end of the step (for the valve's spool)"),
        Var("V_cav_A", "m3", "vapour cavity volume in chamber A (0 while the oil is liquid)"),
        Var("V_cav_B", "m3", "vapour cavity volume in chamber B (0 while the oil is liquid)"),
    ),
    ports=(*_work_ports(_C), Port("rod", "translational", _A, _ROD_MEMBERS, "piston rod: motion out, load back"),
           _signal_out("y"), _signal_out("v"), _signal_out("F"), _signal_out("p_A"), _signal_out("p_B"),
           _signal_out("p_L"), _signal_out("V_cav_A"), _signal_out("V_cav_B")),
    defaults=("cho2001", "cylinder"), specs_path="components.cylinder:SPECS",
)

GEAR_MOTOR = FmuSpec(
    "GearMotor", "actuator", "Gear motor with two compressible chambers, nonlinear internal leakage and friction "
                             "(Kim & Chang 1992)",
    inputs=(
        *_WORK_FLOWS_IN,
        *CHAMBER_ORIFICE_INPUTS,
        Var("T_L", "N.m", "load torque at omega_lin, positive opposing rotation"),
        Var("b_load", "N.m.s/rad", "load damping dT/domega"),
        Var("J_load", "kg.m2", "load inertia turning with the shaft", 0.0, 0.0),
        Var("omega_lin", "rad/s", "speed at which T_L was evaluated"),
    ),
    outputs=(
        Var("omega", "rad/s", "shaft speed"),
        Var("p_A", "Pa", "chamber-A pressure (gauge)"),
        Var("p_B", "Pa", "chamber-B pressure (gauge)"),
        Var("p_L", "Pa", "load pressure p_A - p_B"),
        Var("theta", "rad", "shaft angle"),
        Var("torque", "N.m", "hydraulic torque D_m p_L"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A at the end of the step (for a valve's spool)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B at the end of the step (for a valve's spool)"),
    ),
    ports=(*_work_ports(_C), Port("shaft", "rotational", _A, _SHAFT_MEMBERS, "motor shaft: speed out, load back"),
           _signal_out("omega"), _signal_out("theta"), _signal_out("p_A"), _signal_out("p_B"),
           _signal_out("p_L"), _signal_out("torque")),
    defaults=("kim1992", "gear_motor"), specs_path="components.gear_motor:SPECS",
)

TRANSLATIONAL_LOAD = FmuSpec(
    "TranslationalLoad", "load", "Spring-damper-mass load rigidly attached to a piston; reports force and impedance",
    inputs=(
        Var("y", "m", "piston position"),
        Var("v", "m/s", "piston velocity"),
        Var("F_ext", "N", "external force added to the load reaction"),
        Var("dFext_dt", "N/s", "rate of F_ext over the step (0: held)"),
    ),
    outputs=(
        Var("F_load", "N", "load force on the piston, positive opposing extension"),
        Var("k_load", "N/m", "load stiffness dF/dy"),
        Var("b_load", "N.s/m", "load damping dF/dv"),
        Var("m_load", "kg", "load mass"),
        Var("y_lin", "m", "position at which F_load was evaluated"),
        Var("v_lin", "m/s", "velocity at which F_load was evaluated"),
        Var("dF_dt", "N/s", "rate of F_load at fixed motion over the step (the external force's ramp)"),
        Var("t_F", "s", "time at which F_load was evaluated (end of the load's last step: F_ext ramped on by "
                        "dFext_dt over it)"),
    ),
    ports=(Port("flange", "translational", _L, _ROD_MEMBERS, "attached to an actuator's rod", optional=False),
           _signal_in("F_ext", "dFext_dt", "external force"), _signal_out("F_load")),
    defaults=("cho2001", "translational_load"), specs_path="components.loads:TRANSLATIONAL_SPECS",
)

ROTATIONAL_LOAD = FmuSpec(
    "RotationalLoad", "load", "Inertia with a step-profile or external load torque and damping; reports torque "
                              "and impedance",
    inputs=(
        Var("omega", "rad/s", "shaft speed"),
        Var("T_ext", "N.m", "external load torque added to the profile"),
    ),
    outputs=(
        Var("T_L", "N.m", "load torque, positive opposing rotation"),
        Var("b_load", "N.m.s/rad", "load damping dT/domega"),
        Var("J_load", "kg.m2", "load inertia"),
        Var("omega_lin", "rad/s", "speed at which T_L was evaluated"),
    ),
    ports=(Port("flange", "rotational", _L, _SHAFT_MEMBERS, "attached to a motor's shaft", optional=False),
           _signal_in("T_ext", None, "external torque"), _signal_out("T_L")),
    defaults=("kim1992", "rotational_load"), specs_path="components.loads:ROTATIONAL_SPECS",
)

PID_CONTROLLER = FmuSpec(
    "PIDController", "controller",
    "Digital PID with derivative filter and anti-windup, sampled at its own period, output held",
    inputs=(
        Var("r", "", "reference (unit of the measured quantity)"),
        Var("y", "", "measurement"),
    ),
    outputs=(
        Var("u", "V", "command (held between samples)"),
        Var("e", "", "control error r - y at the last sample"),
    ),
    ports=(_signal_in("r", None, "reference", optional=False), _signal_in("y", None, "measurement", optional=False),
           _signal_out("u"), _signal_out("e")),
    defaults=("cho2001", "pid"), specs_path="components.controllers:PID_SPECS",
)

STATE_FEEDBACK_CONTROLLER = FmuSpec(
    "StateFeedbackController", "controller",
    "Digital state feedback with one-step-ahead estimator on the Brunovsky model; mode 0 feedback "
    "linearisation, 1 Taylor, 2 Taylor + integrator (Kim & Chang 1992)",
    inputs=(
        Var("r", "rad/s", "speed reference"),
        Var("y", "rad/s", "measured motor speed"),
        Var("T_L", "N.m", "load torque (known to the controller, as in the paper)"),
    ),
    outputs=(
        Var("u", "V", "command to the VCCS (held between samples)"),
        Var("v", "rad/s4", "Brunovsky input v(k) actually applied"),
        Var("z1_hat", "rad/s", "estimated z1 = omega for the next sample"),
        Var("z2_hat", "rad/s2", "estimated z2 = domega/dt for the next sample"),
        Var("z3_hat", "rad/s3", "estimated z3 = d2omega/dt2 for the next sample"),
    ),
    ports=(_signal_in("r", None, "speed reference", optional=False),
           _signal_in("y", None, "measured speed", optional=False), _signal_in("T_L", None, "load torque"),
           _signal_out("u"), _signal_out("v"), _signal_out("z1_hat"), _signal_out("z2_hat"), _signal_out("z3_hat")),
    defaults=("kim1992", "state_feedback"), specs_path="components.kim_controller:SPECS",
)

SIGNAL_SOURCE = FmuSpec(
    "SignalSource", "source", "Signal source: constant, step, ramp, sine or step-or-sine; output y(t) at the end of "
                              "each step",
    inputs=(),
    outputs=(Var("y", "", "signal value"),
             Var("dy_dt", "", "rate of y from the right (unit of y per second; 0 on steps), for a receiver's "
                              "rate input")),
    ports=(_signal_out("y", "dy_dt", "the signal and its rate"),),
    defaults=("", ""), specs_path="components.sources:SPECS",
)

#: every FMU of the project by name, in the order of :data:`components.adapters.FMU_NAMES`
FMUS: dict[str, FmuSpec] = {s.name: s for s in (
    PROPORTIONAL_VALVE, CYLINDER, TRANSLATIONAL_LOAD, SERVOVALVE, GEAR_MOTOR, ROTATIONAL_LOAD, PID_CONTROLLER,
    STATE_FEEDBACK_CONTROLLER, SIGNAL_SOURCE)}


def fmu(name: str) -> FmuSpec:
    """The registry entry of FMU ``name`` (KeyError naming the valid ones)."""
    try:
        return FMUS[name]
    except KeyError:
        raise KeyError(f"unknown FMU {name!r}; valid: {', '.join(FMUS)}") from None


def jacobian_inputs(name: str) -> frozenset[str]:
    """The inputs of FMU ``name`` that carry interface information (slopes, rates, times, orifice edges):
    what plain zero-order-hold exchange (``coupling = "zoh"``) leaves unconnected."""
    spec = fmu(name)
    inputs = {v.name for v in spec.inputs}
    out = set()
    for port in spec.ports:
        kind = port.port_kind
        for role, var in port.members:
            if var in inputs and kind.role(role).category in JACOBIAN_CATEGORIES:
                out.add(var)
    return frozenset(out)


def inputs_in(name: str, categories) -> frozenset[str]:
    """The port-member inputs of FMU ``name`` whose role is of one of ``categories`` (``value``, ``point``,
    ``slope``, ``rate``, ``time``, ``edge``)."""
    return _inputs_in(name, frozenset(categories))


@functools.lru_cache(maxsize=256)
def _inputs_in(name: str, categories: frozenset) -> frozenset[str]:     # the master asks at every run
    spec = fmu(name)
    inputs = {v.name for v in spec.inputs}
    return frozenset(var for port in spec.ports for role, var in port.members
                     if var in inputs and port.port_kind.role(role).category in categories)


#: named couplings: the member categories a host connects
COUPLING_CATEGORIES = {
    "interface_jacobian": frozenset(CATEGORIES),
    "zoh": frozenset({"value", "point"}),
}


def coupling_categories(coupling: str) -> frozenset[str]:
    """The member categories of a coupling: a name of :data:`COUPLING_CATEGORIES` or categories joined
    with ``+`` (``value+point+slope``: values and slopes, no rates, times or orifice edges)."""
    if coupling in COUPLING_CATEGORIES:
        return COUPLING_CATEGORIES[coupling]
    parts = frozenset(p.strip() for p in coupling.split("+"))
    bad = sorted(parts - set(CATEGORIES))
    if bad or "value" not in parts:
        raise ValueError(f"unknown coupling {coupling!r}; valid: {', '.join(COUPLING_CATEGORIES)}, or member categories "
                         f"joined with + ({', '.join(CATEGORIES)}; value always)")
    return parts


def rate_input(name: str, variable: str) -> str | None:
    """The rate input of FMU ``name`` that belongs to its signal input ``variable`` (``v_i`` -> ``dvi_dt``), if
    it has one: a signal driving ``variable`` drives it with the signal's rate."""
    port = fmu(name).port(variable)
    if port is None or port.kind != "signal" or port.side != "in" or port.variable("value") != variable:
        return None
    return port.variable("rate")


def check_registry() -> list[str]:
    """Problems of the table itself (every port member an existing variable of the right causality, unique
    names); empty when consistent.  A test runs it."""
    problems = []
    for spec in FMUS.values():
        names = [v.name for v in (*spec.inputs, *spec.outputs)]
        if len(names) != len(set(names)):
            problems.append(f"{spec.name}: duplicate variable names")
        port_names = [p.name for p in spec.ports]
        if len(port_names) != len(set(port_names)):
            problems.append(f"{spec.name}: duplicate port names")
        for port in spec.ports:
            kind = PORT_KINDS.get(port.kind)
            if kind is None or port.side not in kind.sides:
                problems.append(f"{spec.name}.{port.name}: unknown kind/side {port.kind}/{port.side}")
                continue
            for role, var in port.members:
                r = kind.role(role)
                found = spec.var(var)
                want = "output" if r.source == port.side else "input"
                if found is None:
                    problems.append(f"{spec.name}.{port.name}: member {role} -> {var} is not a variable")
                elif found[0] != want:
                    problems.append(f"{spec.name}.{port.name}: member {role} -> {var} is an {found[0]}, "
                                    f"expected an {want}")
            for r in kind.roles:
                if r.required and port.variable(r.name) is None:
                    problems.append(f"{spec.name}.{port.name}: required member {r.name} missing")
    return problems
