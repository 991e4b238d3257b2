"""FMU adapter: proportional pressure control valve (Cho 2001) -- physics in components.pressure_valve."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .kernels import PressureValveKernel, kernel_of
from .ports import publish_orifice
from ..pressure_valve import SPECS, ProportionalPressureValve


class ProportionalValve(Fmi2Slave):
    SPEC = FMUS["ProportionalValve"]
    description = SPEC.description
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = ProportionalPressureValve
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs

    def build(self, params):
        self.physics = ProportionalPressureValve(params)
        self.spool = (0.0, 0.0)
        self._publish(self.fmu_time)

    def _publish(self, t_q):
        self.t_Q = t_q
        x_s, v_s = self.spool
        f = self.physics.flows(x_s, self.p_A, self.p_B)
        self.x_s, self.v_s = x_s, v_s
        self.Q_A, self.Q_B = f.q_a, f.q_b
        self.dQA_dpA, self.dQB_dpB = f.dq_a_dp_a, f.dq_b_dp_b
        self.p_A_lin, self.p_B_lin = self.p_A, self.p_B
        self.dQA_dt, self.dQB_dt = f.dq_a_dx * v_s, f.dq_b_dx * v_s
        self.Q_L = 0.5 * (f.q_a - f.q_b)
        qa, qb = self.physics.ports(x_s, v_s, self.p_A, self.p_B, f)
        publish_orifice(self, qa, "A")
        publish_orifice(self, qb, "B", shared=False)

    def numpy_in_step(self, t, h):      # numpy only for a step size whose discretisation is not kept yet
        return not self.physics.has_discretisation(h)

    def advance(self, t, h):
        kernel = kernel_of(self, PressureValveKernel)
        if kernel:      # the compiled form of the two lines below (components/native/kernels.c), the same floats
            self.__dict__.update(kernel.step(self.spool, self.v_i, self.p_A, self.p_B, h, self.dpA_dt, self.dpB_dt,
                                             self.dvi_dt))
            self.spool = (self.x_s, self.v_s)
            self.t_Q = t + h
            return
        self.spool = self.physics.spool_step(self.spool, self.v_i, self.p_A, self.p_B, h, self.dpA_dt, self.dpB_dt,
                                             self.dvi_dt)
        self._publish(t + h)

    def internal_state(self):
        return list(self.spool)

    def restore_internal(self, state):
        self.spool = tuple(state)
