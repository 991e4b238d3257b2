"""FMU adapter: rotational load (Kim & Chang 1992 load torque) -- physics in components.loads."""
from .base import HydroSlave as Fmi2Slave, Var
from ..loads import ROTATIONAL_SPECS, RotationalLoad as Physics


class RotationalLoad(Fmi2Slave):
    description = "Inertia with a step-profile or external load torque and damping; reports torque and impedance"
    PARAMETERS = ROTATIONAL_SPECS
    PHYSICS = Physics
    DEFAULTS = ("kim1992", "rotational_load")
    INPUTS = (
        Var("omega", "rad/s", "shaft speed"),
        Var("T_ext", "N.m", "external load torque added to the profile"),
    )
    OUTPUTS = (
        Var("T_L", "N.m", "load torque, positive opposing rotation"),
        Var("b_load", "N.m.s/rad", "load damping dT/domega"),
        Var("J_load", "kg.m2", "load inertia"),
        Var("omega_lin", "rad/s", "speed at which T_L was evaluated"),
    )

    def build(self, params):
        self.physics = Physics(params)
        self._publish(self.fmu_time)

    def _publish(self, t):
        port = self.physics.port(t, self.omega, self.T_ext)
        self.T_L, self.b_load, self.J_load, self.omega_lin = port.torque, port.damping, port.inertia, port.omega_lin

    def advance(self, t, h):
        self._publish(t + h)
