"""FMU adapter: translational load (Cho 2001 load spring) -- physics in components.loads."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..loads import TRANSLATIONAL_SPECS, TranslationalLoad as Physics


class TranslationalLoad(Fmi2Slave):
    SPEC = FMUS["TranslationalLoad"]
    description = SPEC.description
    PARAMETERS = TRANSLATIONAL_SPECS
    PHYSICS = Physics
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_translational_load): advance below, on the exchange block
    NATIVE = "translational_load"
    NATIVE_GATHER = ("y", "v", "F_ext", "dFext_dt")
    NATIVE_SCATTER = ("F_load", "k_load", "b_load", "m_load", "y_lin", "v_lin", "dF_dt", "t_F")
    NATIVE_BODY = 4

    def build(self, params):
        self.physics = Physics(params)
        self._publish(self.fmu_time, 0.0)

    def _publish(self, t, ahead):
        port = self.physics.port(self.y, self.v, self.F_ext, self.dFext_dt, ahead)
        self.F_load, self.k_load, self.b_load, self.m_load = port.force, port.stiffness, port.damping, port.mass
        self.y_lin, self.v_lin, self.dF_dt = port.y_lin, port.v_lin, port.dforce_dt
        self.t_F = t + ahead

    def advance(self, t, h):
        self._publish(t, h)

    def native_prime(self, mem, body, h):
        p = self.physics
        mem[body:body + 4] = [p.k, p.b, p.m, p.y0]
        return True
