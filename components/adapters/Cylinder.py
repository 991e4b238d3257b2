"""FMU adapter: double-acting cylinder (Cho 2001) -- physics in components.cylinder."""
import numpy as np

from .base import HydroSlave as Fmi2Slave
from ..registry import FMUS
from .ports import chamber_port
from ..cylinder import SPECS, DoubleActingCylinder
from ..interfaces import TranslationalLoadPort, evaluation_offset


class Cylinder(Fmi2Slave):
    SPEC = FMUS["Cylinder"]
    description = SPEC.description
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = DoubleActingCylinder
    DEFAULTS = SPEC.defaults
    INPUTS = SPEC.inputs
    OUTPUTS = SPEC.outputs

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

    def advance(self, t, h):
        if self.m_load < 0.0:
            self.fail(f"{self.instance_name}: input m_load = {self.m_load} kg must be >= 0 kg")
        tau_q, tau_f = evaluation_offset(self.t_Q, t, h), evaluation_offset(self.t_F, t, h)
        ports = self._ports(tau_q, tau_f)          # the step's inputs: the same ports for the step and the rates
        self.x = self.physics.step(self.x, h, *ports)
        self._publish(h, tau_q, tau_f, ports)

    def internal_state(self):
        return [float(c) for c in self.x]

    def restore_internal(self, state):
        self.x = np.array(state, dtype=float)
