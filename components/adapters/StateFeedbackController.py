"""FMU adapter: Kim & Chang (1992) digital state feedback -- physics in components.kim_controller."""
from .base import HydroSlave as Fmi2Slave, Var
from ..kim_controller import SPECS, StateFeedback, default_parameters


class StateFeedbackController(Fmi2Slave):
    description = ("Digital state feedback with one-step-ahead estimator on the Brunovsky model; "
                   "mode 0 feedback linearisation, 1 Taylor, 2 Taylor + integrator (Kim & Chang 1992)")
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = StateFeedback
    DEFAULTS = ("kim1992", "state_feedback")
    INPUTS = (
        Var("r", "rad/s", "speed reference"),
        Var("y", "rad/s", "measured motor speed"),
        Var("T_L", "N.m", "load torque (known to the controller, as in the paper)"),
    )
    OUTPUTS = (
        Var("u", "V", "command to the VCCS (held between samples)"),
        Var("v", "rad/s4", "Brunovsky input v(k) actually applied"),
        Var("z1_hat", "rad/s", "estimated z1 = omega for the next sample"),
        Var("z2_hat", "rad/s2", "estimated z2 = domega/dt for the next sample"),
        Var("z3_hat", "rad/s3", "estimated z3 = d2omega/dt2 for the next sample"),
    )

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

    def advance(self, t, h):
        self.physics.advance(t, h, {"r": self.r, "y": self.y, "T_L": self.T_L})
        self._publish()

    def internal_state(self):
        return self.sampled_state()

    def restore_internal(self, state):
        self.restore_sampled(state)
