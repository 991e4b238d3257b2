"""FMU adapter: gear motor (Kim & Chang 1992) -- physics in components.gear_motor."""
from .base import HydroSlave as Fmi2Slave, Var
from .ports import ORIFICE_INPUTS, orifice_fields
from ..gear_motor import SPECS, GearMotor as Physics
from ..interfaces import FlowPort, RotationalLoadPort, evaluation_offset


class GearMotor(Fmi2Slave):
    description = "Gear motor with compressible volume, nonlinear leakage and friction (Kim & Chang 1992)"
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = ("kim1992", "gear_motor")
    INPUTS = (
        Var("Q_L", "m3/s", "valve load flow at p_lin"),
        Var("dQ_dp", "m3/(s.Pa)", "valve slope dQ_L/dP_L (0: plain exchange)"),
        Var("p_lin", "Pa", "load pressure at which Q_L was evaluated"),
        Var("dQ_dt", "m3/s2", "rate of change of Q_L"),
        Var("t_Q", "s", "time at which Q_L was evaluated (not connected, or at most the step start: at the step "
                        "start)"),
        *ORIFICE_INPUTS,
        Var("T_L", "N.m", "load torque at omega_lin, positive opposing rotation"),
        Var("b_load", "N.m.s/rad", "load damping dT/domega"),
        Var("J_load", "kg.m2", "load inertia turning with the shaft", 0.0, 0.0),
        Var("omega_lin", "rad/s", "speed at which T_L was evaluated"),
    )
    OUTPUTS = (
        Var("omega", "rad/s", "shaft speed"),
        Var("p_L", "Pa", "load pressure"),
        Var("theta", "rad", "shaft angle"),
        Var("torque", "N.m", "hydraulic torque D_m p_L"),
    )

    def build(self, params):
        self.physics = Physics(params)
        self.x = self.physics.initial_state()
        self._publish()

    def _publish(self):
        self.omega, self.p_L, self.theta = self.x
        self.torque = self.physics.dm * self.p_L

    def advance(self, t, h):
        if self.J_load < 0.0:
            self.fail(f"{self.instance_name}: input J_load = {self.J_load} kg.m2 must be >= 0 kg.m2")
        q = FlowPort(self.Q_L, self.dQ_dp, self.p_lin, self.dQ_dt, evaluation_offset(self.t_Q, t, h),
                     **orifice_fields(self))
        load = RotationalLoadPort(self.T_L, self.b_load, self.J_load, self.omega_lin)
        self.x = self.physics.step(self.x, h, q, load)
        self._publish()

    def internal_state(self):
        return list(self.x)

    def restore_internal(self, state):
        self.x = list(state)
