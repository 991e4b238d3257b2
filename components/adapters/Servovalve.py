"""FMU adapter: servovalve (Kim & Chang 1992) -- physics in components.servovalve."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .kernels import VALVE_PORT_NAMES, ServovalveKernel, kernel_of
from .ports import publish_orifice
from ..servovalve import SPECS, Servovalve as Physics


class Servovalve(Fmi2Slave):
    SPEC = FMUS["Servovalve"]
    description = SPEC.description
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_servovalve): the kernel's step below, on the exchange block
    NATIVE = "servovalve"
    NATIVE_GATHER = ("u", "du_dt", "p_A", "p_B")
    NATIVE_SCATTER = ("x_v", *VALVE_PORT_NAMES, "t_Q")
    NATIVE_BODY = 7 + 1

    def build(self, params):
        self.physics = Physics(params)
        self.spool = params.initial_spool
        self._publish(self.fmu_time)

    def _publish(self, t_q):
        self.t_Q = t_q
        qa, qb = self.physics.ports(self.spool, self.u, self.p_A, self.p_B)
        self.x_v = self.spool
        self.Q_A, self.Q_B, self.dQA_dpA, self.dQB_dpB = qa.q, qb.q, qa.dq_dp, qb.dq_dp
        self.p_A_lin, self.p_B_lin, self.dQA_dt, self.dQB_dt = qa.p_lin, qb.p_lin, qa.dq_dt, qb.dq_dt
        self.Q_L = 0.5 * (qa.q - qb.q)
        publish_orifice(self, qa, "A")
        publish_orifice(self, qb, "B", shared=False)

    def advance(self, t, h):
        kernel = kernel_of(self, ServovalveKernel)
        if kernel:      # the compiled form of the two lines below (components/native/kernels.c), the same floats
            self.__dict__.update(kernel.step(self.spool, self.u, self.du_dt, h, self.p_A, self.p_B))
            self.t_Q = t + h
            return
        self.spool = self.physics.spool_step(self.spool, self.u, h, self.du_dt)
        self._publish(t + h)

    def native_prime(self, mem, body, h):
        kernel = self.__dict__.get("_kernel")
        if not kernel or kernel.physics is not self.physics:
            return False
        mem[body:body + 8] = [*kernel.constants, self.spool]
        return True

    def native_take(self, mem, body):
        self.spool = mem[body + 7]

    def internal_state(self):
        return [self.spool]

    def restore_internal(self, state):
        self.spool = state[0]
