"""FMU adapter: gear motor (Kim & Chang 1992) -- physics in components.gear_motor."""
from .base import HydroSlave as Fmi2Slave, Var
from .ports import CHAMBER_ORIFICE_INPUTS, orifice_fields
from ..gear_motor import SPECS, GearMotor as Physics
from ..interfaces import FlowPort, RotationalLoadPort, evaluation_offset


class GearMotor(Fmi2Slave):
    description = ("Gear motor with two compressible chambers, nonlinear internal leakage and friction "
                   "(Kim & Chang 1992)")
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = ("kim1992", "gear_motor")
    INPUTS = (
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
        *CHAMBER_ORIFICE_INPUTS,
        Var("T_L", "N.m", "load torque at omega_lin, positive opposing rotation"),
        Var("b_load", "N.m.s/rad", "load damping dT/domega"),
        Var("J_load", "kg.m2", "load inertia turning with the shaft", 0.0, 0.0),
        Var("omega_lin", "rad/s", "speed at which T_L was evaluated"),
    )
    OUTPUTS = (
        Var("omega", "rad/s", "shaft speed"),
        Var("p_A", "Pa", "chamber-A pressure (gauge)"),
        Var("p_B", "Pa", "chamber-B pressure (gauge)"),
        Var("p_L", "Pa", "load pressure p_A - p_B"),
        Var("theta", "rad", "shaft angle"),
        Var("torque", "N.m", "hydraulic torque D_m p_L"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A at the end of the step (for a valve's spool)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B at the end of the step (for a valve's spool)"),
    )

    def build(self, params):
        self.physics = Physics(params)
        self.x = self.physics.initial_state()
        self._publish(self.physics.derivative_function(*self._ports()))

    def _ports(self, tau_q: float = 0.0):
        qa = FlowPort(self.Q_A, self.dQA_dpA, self.p_A_lin, self.dQA_dt, tau_q, **orifice_fields(self, "A"))
        qb = FlowPort(self.Q_B, self.dQB_dpB, self.p_B_lin, self.dQB_dt, tau_q, **orifice_fields(self, "B"))
        return qa, qb, RotationalLoadPort(self.T_L, self.b_load, self.J_load, self.omega_lin)

    def _publish(self, f, h: float = 0.0):
        """Outputs of the state; ``dpA_dt``, ``dpB_dt`` from ``f`` (the step's derivative function) at its end."""
        self.omega, self.p_A, self.p_B, self.theta = self.x
        self.p_L = self.p_A - self.p_B
        self.torque = self.physics.dm * self.p_L
        _, self.dpA_dt, self.dpB_dt = f(self.x[0], self.x[1], self.x[2], h)

    def advance(self, t, h):
        if self.J_load < 0.0:
            self.fail(f"{self.instance_name}: input J_load = {self.J_load} kg.m2 must be >= 0 kg.m2")
        ports = self._ports(evaluation_offset(self.t_Q, t, h))
        f = self.physics.derivative_function(*ports)
        self.x = self.physics.step(self.x, h, *ports, f=f)
        self._publish(f, h)

    def internal_state(self):
        return list(self.x)

    def restore_internal(self, state):
        self.x = list(state)
