"""FMU adapter: gear motor (Kim & Chang 1992) -- physics in components.gear_motor."""
import operator

from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .kernels import GearMotorKernel, kernel_of
from .ports import chamber_port, port_field_names, port_fields
from ..gear_motor import SPECS, GearMotor as Physics
from ..interfaces import RotationalLoadPort, evaluation_offset

#: the rotational load port's inputs, in RotationalLoadPort's field order
_LOAD_NAMES = ("T_L", "b_load", "J_load", "omega_lin")
_LOAD_FIELDS = operator.attrgetter(*_LOAD_NAMES)
#: the length of GearMotorKernel's constants (kernels.c: M_COUNT), followed in the native body by the state
_CONSTANTS = 16


class GearMotor(Fmi2Slave):
    SPEC = FMUS["GearMotor"]
    description = SPEC.description
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_gear_motor): the step below with the kernel, on the exchange block
    NATIVE = "gear_motor"
    NATIVE_GATHER = ("t_Q", *port_field_names("A"), *port_field_names("B"), *_LOAD_NAMES)
    NATIVE_SCATTER = ("omega", "p_A", "p_B", "p_L", "theta", "torque", "dpA_dt", "dpB_dt")
    NATIVE_BODY = _CONSTANTS + 4

    def build(self, params):
        self.physics = Physics(params)
        self.x = self.physics.initial_state()
        self._publish(self.physics.derivative_function(*self._ports()))

    def _ports(self, tau_q: float = 0.0):
        qa = chamber_port(self, "A", tau_q)
        qb = chamber_port(self, "B", tau_q)
        return qa, qb, RotationalLoadPort(*_LOAD_FIELDS(self))

    def _publish(self, f, h: float = 0.0):
        """Outputs of the state; ``dpA_dt``, ``dpB_dt`` from ``f`` (the step's derivative function) at its end."""
        _, dpa, dpb = f(self.x[0], self.x[1], self.x[2], h)
        self._outputs(dpa, dpb)

    def _outputs(self, dpa: float, dpb: float):
        self.omega, self.p_A, self.p_B, self.theta = self.x
        self.p_L = self.p_A - self.p_B
        self.torque = self.physics.dm * self.p_L
        self.dpA_dt, self.dpB_dt = dpa, dpb

    def advance(self, t, h):
        if self.J_load < 0.0:
            self.fail(f"{self.instance_name}: input J_load = {self.J_load} kg.m2 must be >= 0 kg.m2")
        tau_q = evaluation_offset(self.t_Q, t, h)
        kernel = kernel_of(self, GearMotorKernel)
        if kernel:      # the compiled form of the steps below (components/native/kernels.c), the same floats
            done = kernel.step(h, tau_q, self.x, port_fields(self, "A"), port_fields(self, "B"), _LOAD_FIELDS(self))
            if done is not None:
                self.x, dpa, dpb = done
                self._outputs(dpa, dpb)
                return
        ports = self._ports(tau_q)
        f = self.physics.derivative_function(*ports)
        self.x = self.physics.step(self.x, h, *ports, f=f)
        self._publish(f, h)

    def native_prime(self, mem, body, h):
        kernel = self.__dict__.get("_kernel")
        if not kernel or kernel.physics is not self.physics:
            return False
        mem[body:body + _CONSTANTS + 4] = [*kernel.constants, *(float(c) for c in self.x)]
        return True

    def native_take(self, mem, body):
        self.x = mem[body + _CONSTANTS:body + _CONSTANTS + 4]

    def internal_state(self):
        return list(self.x)

    def restore_internal(self, state):
        self.x = list(state)
