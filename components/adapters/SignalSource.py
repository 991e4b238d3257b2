"""FMU adapter: a signal source (step, ramp, sine ...) -- physics in components.sources."""
from .base import HydroSlave as Fmi2Slave, Var
from ..sources import DEFAULTS, SPECS, from_parameters


class SignalSource(Fmi2Slave):
    description = "Signal source: constant, step, ramp, sine or step-or-sine; output y(t) at the end of each step"
    PARAMETERS = SPECS
    PHYSICS = staticmethod(from_parameters)
    OUTPUTS = (Var("y", "", "signal value"),)

    @classmethod
    def default_values(cls):
        return dict(DEFAULTS)

    def build(self, params):
        self.physics = from_parameters(params)
        self.y = self.physics(self.fmu_time)

    def advance(self, t, h):
        self.y = self.physics(t + h)
