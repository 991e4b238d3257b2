"""FMU adapter: double-acting cylinder (Cho 2001) -- physics in components.cylinder."""
import numpy as np

from .base import HydroSlave as Fmi2Slave, Var
from .ports import CHAMBER_ORIFICE_INPUTS, orifice_fields
from ..cylinder import SPECS, DoubleActingCylinder
from ..interfaces import FlowPort, TranslationalLoadPort, evaluation_offset


class Cylinder(Fmi2Slave):
    description = "Double-acting cylinder: two compressible chambers, piston with friction and end stops (Cho 2001)"
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = DoubleActingCylinder
    DEFAULTS = ("cho2001", "cylinder")
    INPUTS = (
        Var("Q_A", "m3/s", "flow into chamber A at p_A_lin"),
        Var("Q_B", "m3/s", "flow into chamber B at p_B_lin"),
        Var("dQA_dpA", "m3/(s.Pa)", "supply slope dQ_A/dp_A (0: plain exchange)"),
        Var("dQB_dpB", "m3/(s.Pa)", "supply slope dQ_B/dp_B (0: plain exchange)"),
        Var("p_A_lin", "Pa", "pressure at which Q_A was evaluated"),
        Var("p_B_lin", "Pa", "pressure at which Q_B was evaluated"),
        Var("dQA_dt", "m3/s2", "rate of change of Q_A"),
        Var("dQB_dt", "m3/s2", "rate of change of Q_B"),
        Var("t_Q", "s", "time at which Q_A, Q_B were evaluated (not connected, or at most the step start: at the "
                        "step start)"),
        *CHAMBER_ORIFICE_INPUTS,
        Var("F_load", "N", "load force on the piston at (y_lin, v_lin), positive opposing extension"),
        Var("k_load", "N/m", "load stiffness dF/dy"),
        Var("b_load", "N.s/m", "load damping dF/dv"),
        Var("m_load", "kg", "load mass moving with the piston", 0.0, 0.0),
        Var("y_lin", "m", "position at which F_load was evaluated"),
        Var("v_lin", "m/s", "velocity at which F_load was evaluated"),
        Var("dF_dt", "N/s", "rate of F_load at fixed motion over the step (0: held)"),
        Var("t_F", "s", "time at which F_load was evaluated (not connected, or at most the step start: at the "
                        "step start)"),
    )
    OUTPUTS = (
        Var("p_A", "Pa", "chamber-A pressure (gauge)"),
        Var("p_B", "Pa", "chamber-B pressure (gauge)"),
        Var("p_L", "Pa", "load pressure p_A - p_B"),
        Var("y", "m", "piston position"),
        Var("v", "m/s", "piston velocity"),
        Var("F", "N", "actuator force A_A p_A - A_B p_B - F_friction (eq. 3.3)"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A at the end of the step (for the valve's spool)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B at the end of the step (for the valve's spool)"),
        Var("V_cav_A", "m3", "vapour cavity volume in chamber A (0 while the oil is liquid)"),
        Var("V_cav_B", "m3", "vapour cavity volume in chamber B (0 while the oil is liquid)"),
    )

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
        qa = FlowPort(self.Q_A, self.dQA_dpA, self.p_A_lin, self.dQA_dt, tau_q, **orifice_fields(self, "A"))
        qb = FlowPort(self.Q_B, self.dQB_dpB, self.p_B_lin, self.dQB_dt, tau_q, **orifice_fields(self, "B"))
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
