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
