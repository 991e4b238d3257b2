"""FMU adapter: proportional pressure control valve (Cho 2001) -- physics in components.pressure_valve."""
from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .kernels import PressureValveKernel, kernel_of
from .ports import publish_orifice
from ..pressure_valve import SPECS, ProportionalPressureValve

#: the native body (kernels.c: hs_native_pressure_valve): the kernel's 7 constants, the spool and the slot of
#: the last native step, then discretisations of up to _SLOTS step sizes, each the step size and its 8 values
_SPOOL, _SLOT0, _SLOTS, _SLOT = 7, 7 + 3, 32, 9


class ProportionalValve(Fmi2Slave):
    SPEC = FMUS["ProportionalValve"]
    description = SPEC.description
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = ProportionalPressureValve
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_pressure_valve): the kernel's step below, on the exchange block, for
    # the step sizes whose discretisations its own steps made
    NATIVE = "pressure_valve"
    NATIVE_GATHER = ("v_i", "p_A", "p_B", "dpA_dt", "dpB_dt", "dvi_dt")
    NATIVE_SCATTER = (*PressureValveKernel.NAMES, "t_Q")
    NATIVE_BODY = _SLOT0 + _SLOTS * _SLOT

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

    def native_prime(self, mem, body, h):
        kernel = self.__dict__.get("_kernel")
        if not kernel or kernel.physics is not self.physics or not self.physics.has_discretisation(h):
            return False
        mem[body:body + _SLOT0 - 1] = [*kernel.constants, *self.spool]
        if kernel is not self.__dict__.get("_native_kernel"):
            # a new physics (an initialisation, a restored state): the slots get the step sizes it knows (those
            # of this spool in this process: the runs before this one), this step's last
            self._native_kernel, self._native_next = kernel, 0
            for k in range(_SLOTS):
                mem[body + _SLOT0 + k * _SLOT] = 0.0
            known = [x for x in self.physics.discretised_steps() if x != h][-(_SLOTS - 1):]
            for x in (*known, h):
                self._native_slot(mem, body, x)
        elif h not in [mem[body + _SLOT0 + k * _SLOT] for k in range(_SLOTS)]:
            self._native_slot(mem, body, h)
        return True

    def _native_slot(self, mem, body, h):
        """The discretisation of ``h`` into the next native slot (the oldest is replaced)."""
        phi, gamma0, gamma1 = self.physics._discretisation(h)
        at = body + _SLOT0 + self._native_next * _SLOT
        mem[at:at + _SLOT] = [h, *phi, *gamma0, *gamma1]
        self._native_next = (self._native_next + 1) % _SLOTS

    def native_take(self, mem, body):
        self.spool = (mem[body + _SPOOL], mem[body + _SPOOL + 1])

    def internal_state(self):
        return list(self.spool)

    def restore_internal(self, state):
        self.spool = tuple(state)
