"""FMU adapter: a signal source (step, ramp, sine ...) -- physics in components.sources."""
from .base import HydroSlave as Fmi2Slave, Var
from ..sources import DEFAULTS, SPECS, from_parameters, rate_from_parameters


class SignalSource(Fmi2Slave):
    description = "Signal source: constant, step, ramp, sine or step-or-sine; output y(t) at the end of each step"
    PARAMETERS = SPECS
    PHYSICS = staticmethod(from_parameters)
    OUTPUTS = (Var("y", "", "signal value"),
               Var("dy_dt", "", "rate of y from the right (unit of y per second; 0 on steps), for a receiver's "
                                "rate input"))

    @classmethod
    def default_values(cls):
        return dict(DEFAULTS)

    def build(self, params):
        self.physics = from_parameters(params)
        self.rate = rate_from_parameters(params)
        self.y, self.dy_dt = self.physics(self.fmu_time), self.rate(self.fmu_time)

    def restore_internal(self, state):
        self.rate = rate_from_parameters(self.parameter_set())

    def advance(self, t, h):
        self.y, self.dy_dt = self.physics(t + h), self.rate(t + h)
