"""FMU adapter: rotational load (Kim & Chang 1992 load torque) -- physics in components.loads."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..loads import ROTATIONAL_SPECS, RotationalLoad as Physics


class RotationalLoad(Fmi2Slave):
    SPEC = FMUS["RotationalLoad"]
    description = SPEC.description
    PARAMETERS = ROTATIONAL_SPECS
    PHYSICS = Physics
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_rotational_load): advance below, on the exchange block
    NATIVE = "rotational_load"
    NATIVE_GATHER = ("omega", "T_ext")
    NATIVE_SCATTER = ("T_L", "b_load", "J_load", "omega_lin")
    NATIVE_BODY = 6

    def build(self, params):
        self.physics = Physics(params)
        self._publish(self.fmu_time)

    def _publish(self, t):
        port = self.physics.port(t, self.omega, self.T_ext)
        self.T_L, self.b_load, self.J_load, self.omega_lin = port.torque, port.damping, port.inertia, port.omega_lin

    def advance(self, t, h):
        self._publish(t + h)

    def native_prime(self, mem, body, h):
        p = self.physics
        mem[body:body + 6] = [p._step_torque, p._base_torque, p._on, p._off, p.b, p.j]
        return True
