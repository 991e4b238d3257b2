"""FMU adapter: proportional pressure control valve (Cho 2001) -- physics in components.pressure_valve."""
from .base import HydroSlave as Fmi2Slave, Var
from .ports import CHAMBER_ORIFICE_OUTPUTS, publish_orifice
from ..pressure_valve import SPECS, ProportionalPressureValve


class ProportionalValve(Fmi2Slave):
    description = "Proportional pressure control valve with reaction pin and four underlapped throttles (Cho 2001)"
    NUMPY_PHYSICS = True
    PARAMETERS = SPECS
    PHYSICS = ProportionalPressureValve
    DEFAULTS = ("cho2001", "pressure_valve")
    INPUTS = (
        Var("v_i", "V", "solenoid command voltage"),
        Var("p_A", "Pa", "pressure of chamber A (cylinder side 1)"),
        Var("p_B", "Pa", "pressure of chamber B (cylinder side 2)"),
        Var("dpA_dt", "Pa/s", "rate of change of p_A (0: pressures held over the step)"),
        Var("dpB_dt", "Pa/s", "rate of change of p_B (0: pressures held over the step)"),
        Var("dvi_dt", "V/s", "rate of change of v_i over the step (0: command held, as from a sampled controller)"),
    )
    OUTPUTS = (
        Var("x_s", "m", "spool position"),
        Var("v_s", "m/s", "spool velocity"),
        Var("Q_A", "m3/s", "net flow into chamber A at p_A_lin"),
        Var("Q_B", "m3/s", "net flow into chamber B at p_B_lin"),
        Var("dQA_dpA", "m3/(s.Pa)", "slope dQ_A/dp_A (interface Jacobian)"),
        Var("dQB_dpB", "m3/(s.Pa)", "slope dQ_B/dp_B (interface Jacobian)"),
        Var("p_A_lin", "Pa", "chamber-A pressure at which Q_A was evaluated"),
        Var("p_B_lin", "Pa", "chamber-B pressure at which Q_B was evaluated"),
        Var("dQA_dt", "m3/s2", "rate of change of Q_A from the spool motion"),
        Var("dQB_dt", "m3/s2", "rate of change of Q_B from the spool motion"),
        Var("Q_L", "m3/s", "load flow (Q_A - Q_B)/2, eq. 2.7"),
        Var("t_Q", "s", "time at which Q_A and Q_B were evaluated (end of the valve's last step)"),
        *CHAMBER_ORIFICE_OUTPUTS,
    )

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

    def advance(self, t, h):
        self.spool = self.physics.spool_step(self.spool, self.v_i, self.p_A, self.p_B, h, self.dpA_dt, self.dpB_dt,
                                             self.dvi_dt)
        self._publish(t + h)

    def internal_state(self):
        return list(self.spool)

    def restore_internal(self, state):
        self.spool = tuple(state)
