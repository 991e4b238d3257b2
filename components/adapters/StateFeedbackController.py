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

    @classmethod
    def default_values(cls):
        return dict(default_parameters())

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
