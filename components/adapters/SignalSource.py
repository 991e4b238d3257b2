"""FMU adapter: a signal source (step, ramp, sine ...) -- physics in components.sources."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..sources import DEFAULTS, SPECS, from_parameters, rate_from_parameters


def _signal_and_rate(params):
    """The physics of the FMU: its signal ``y(t)`` and rate ``dy/dt(t)`` (the attribute ``rate`` is the
    parameter of that name, the ramp slope)."""
    return from_parameters(params), rate_from_parameters(params)


class SignalSource(Fmi2Slave):
    SPEC = FMUS["SignalSource"]
    description = SPEC.description
    PARAMETERS = SPECS
    PHYSICS = staticmethod(_signal_and_rate)
    OUTPUTS = SPEC.outputs

    @classmethod
    def default_values(cls):
        return dict(DEFAULTS)

    def build(self, params):
        self.physics = _signal_and_rate(params)
        self._publish(self.fmu_time)

    def _publish(self, t):
        signal, rate = self.physics
        self.y, self.dy_dt = signal(t), rate(t)

    def advance(self, t, h):
        self._publish(t + h)
