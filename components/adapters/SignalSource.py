"""FMU adapter: a signal source (step, ramp, sine ...) -- physics in components.sources."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..sources import DEFAULTS, SPECS, TIME_TOLERANCE, angular_frequency, from_parameters, rate_from_parameters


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
    # the native step (kernels.c: hs_native_signal_source): the signal and its rate at the step's end
    NATIVE = "signal_source"
    NATIVE_SCATTER = ("y", "dy_dt")
    NATIVE_BODY = 14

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

    def native_prime(self, mem, body, h):
        # the parameters the signal was built from (fixed after the initialisation; a restored state rebuilds it
        # from its own), 2 pi f and the switching tolerance of components.sources
        mem[body:body + 14] = [self.kind, self.value, self.initial, self.final, self.time, self.start, self.stop,
                               self.rate, self.amplitude, self.frequency, self.offset, self.phase,
                               angular_frequency(self.frequency), TIME_TOLERANCE]
        return True
