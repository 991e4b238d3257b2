"""FMU adapter: double-acting cylinder (Cho 2001) -- physics in components.cylinder."""
import operator

import numpy as np

from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .kernels import CylinderKernel, kernel_of
from .ports import chamber_port, port_field_names, port_fields
from ..cylinder import SPECS, DoubleActingCylinder
from ..interfaces import TranslationalLoadPort, evaluation_offset

#: the translational load port's inputs, in TranslationalLoadPort's field order (its tau_lin apart)
_LOAD_NAMES = ("F_load", "k_load", "b_load", "m_load", "y_lin", "v_lin", "dF_dt")
_LOAD_FIELDS = operator.attrgetter(*_LOAD_NAMES)
#: the length of CylinderKernel's constants (kernels.c: C_COUNT), followed in the native body by the state
_CONSTANTS = 18


class Cylinder(Fmi2Slave):
    SPEC = FMUS["Cylinder"]
    description = SPEC.description
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = DoubleActingCylinder
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs
    # the native step (kernels.c: hs_native_cylinder): the step below with the kernel, on the exchange block
    NATIVE = "cylinder"
    NATIVE_GATHER = ("t_Q", "t_F", *port_field_names("A"), *port_field_names("B"), *_LOAD_NAMES)
    NATIVE_SCATTER = CylinderKernel.NAMES
    NATIVE_BODY = _CONSTANTS + 4

    def build(self, params):
        self.physics = DoubleActingCylinder(params)
        self.x = self.physics.initial_state()
        self._publish()

    def _publish(self, h: float = 0.0, tau_q: float = 0.0, tau_f: float = 0.0, ports=None):
        pa, pb = (float(c) for c in self.physics.pressures(self.x))
        y, v = float(self.x[2]), float(self.x[3])
        self.p_A, self.p_B, self.p_L, self.y, self.v = pa, pb, pa - pb, y, v
        self.V_cav_A, self.V_cav_B = self.physics.cavity_volumes(self.x)
        self.F = self.physics.actuator_force(self.x)
        self.dpA_dt, self.dpB_dt = self.physics.pressure_rates(self.x, h, *(ports or self._ports(tau_q, tau_f)))

    def _ports(self, tau_q: float = 0.0, tau_f: float = 0.0):
        qa = chamber_port(self, "A", tau_q)
        qb = chamber_port(self, "B", tau_q)
        load = TranslationalLoadPort(self.F_load, self.k_load, self.b_load, self.m_load, self.y_lin, self.v_lin,
                                     self.dF_dt, tau_f)
        return qa, qb, load

    def numpy_in_step(self, t, h):      # the compiled step needs no numpy error state; the Python form does
        return not kernel_of(self, CylinderKernel)

    def advance(self, t, h):
        if self.m_load < 0.0:
            self.fail(f"{self.instance_name}: input m_load = {self.m_load} kg must be >= 0 kg")
        tau_q, tau_f = evaluation_offset(self.t_Q, t, h), evaluation_offset(self.t_F, t, h)
        kernel = kernel_of(self, CylinderKernel)
        if kernel:      # the compiled form of the lines below (components/native/kernels.c)
            done = kernel.step(h, tau_q, self.x, port_fields(self, "A"), port_fields(self, "B"),
                               (*_LOAD_FIELDS(self), tau_f))
            if done is not None:
                self.x, outputs = done
                self.__dict__.update(outputs)
                return
            with np.errstate(all="raise"):      # declined: the Python form takes the step and says why
                self._advance_python(t, h, tau_q, tau_f)
            return
        self._advance_python(t, h, tau_q, tau_f)

    def _advance_python(self, t, h, tau_q, tau_f):
        ports = self._ports(tau_q, tau_f)          # the step's inputs: the same ports for the step and the rates
        self.x = self.physics.step(self.x, h, *ports)
        self._publish(h, tau_q, tau_f, ports)

    def native_prime(self, mem, body, h):
        kernel = self.__dict__.get("_kernel")
        if not kernel or kernel.physics is not self.physics:
            return False
        mem[body:body + _CONSTANTS] = list(kernel.constants)
        mem[body + _CONSTANTS:body + _CONSTANTS + 4] = [float(c) for c in self.x]
        return True

    def native_take(self, mem, body):
        self.x = mem[body + _CONSTANTS:body + _CONSTANTS + 4]

    def internal_state(self):
        return [float(c) for c in self.x]

    def restore_internal(self, state):
        self.x = np.array(state, dtype=float)
