"""FMU adapter: sampled PID controller (Cho 2001 eqs. 3.6/3.7) -- physics in components.controllers."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..controllers import PID, PID_SPECS


class PIDController(Fmi2Slave):
    SPEC = FMUS["PIDController"]
    description = SPEC.description
    PARAMETERS = PID_SPECS
    PHYSICS = PID
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_sampled_hold): a step between samples holds the outputs
    NATIVE = "sampled_hold"
    NATIVE_BODY = 4

    def build(self, params):
        self.physics = PID(params)
        self.u = self.physics.initial_sample(self.fmu_time, {"r": self.r, "y": self.y})
        self.e = self.physics.state[2]

    def advance(self, t, h):
        self.u = self.physics.advance(t, h, {"r": self.r, "y": self.y})
        self.e = self.physics.state[2]

    def internal_state(self):
        return self.sampled_state()

    def restore_internal(self, state):
        self.restore_sampled(state)

    def native_prime(self, mem, body, h):
        return self.prime_sampled(mem, body)
