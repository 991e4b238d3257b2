"""FMU adapter: gear motor (Kim & Chang 1992) -- physics in components.gear_motor."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .ports import chamber_port
from ..gear_motor import SPECS, GearMotor as Physics
from ..interfaces import RotationalLoadPort, evaluation_offset


class GearMotor(Fmi2Slave):
    SPEC = FMUS["GearMotor"]
    description = SPEC.description
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs

    def build(self, params):
        self.physics = Physics(params)
        self.x = self.physics.initial_state()
        self._publish(self.physics.derivative_function(*self._ports()))

    def _ports(self, tau_q: float = 0.0):
        qa = chamber_port(self, "A", tau_q)
        qb = chamber_port(self, "B", tau_q)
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
