"""FMU adapter: Kim & Chang (1992) digital state feedback -- physics in components.kim_controller."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from ..kim_controller import SPECS, StateFeedback, default_parameters


class StateFeedbackController(Fmi2Slave):
    SPEC = FMUS["StateFeedbackController"]
    description = SPEC.description
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = StateFeedback
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_sampled_hold): a step between samples holds the outputs
    NATIVE = "sampled_hold"
    NATIVE_BODY = 4

    #: the defaults, made once (a ParameterSet of 30 checked values was 2 % of a short run, asked for at every
    #: instantiation and reset and by the scenario's derived columns)
    _DEFAULT_VALUES: dict | None = None

    @classmethod
    def default_values(cls):
        if cls._DEFAULT_VALUES is None:
            cls._DEFAULT_VALUES = dict(default_parameters())
        return dict(cls._DEFAULT_VALUES)

    def build(self, params):
        self.physics = StateFeedback(params)
        self.physics.initial_sample(self.fmu_time, {"r": self.r, "y": self.y, "T_L": self.T_L})
        self._publish()

    def _publish(self):
        st = self.physics.state
        self.u = self.physics.u
        self.z1_hat, self.z2_hat, self.z3_hat, self.v = st[0], st[1], st[2], st[4]

    def numpy_in_step(self, t, h):      # between samples the controller holds its output: no numpy
        return self.physics.before_first is not None or self.physics.clock.is_due(t, h)

    def advance(self, t, h):
        self.physics.advance(t, h, {"r": self.r, "y": self.y, "T_L": self.T_L})
        self._publish()

    def internal_state(self):
        return self.sampled_state()

    def restore_internal(self, state):
        self.restore_sampled(state)

    def native_prime(self, mem, body, h):
        return self.prime_sampled(mem, body)
