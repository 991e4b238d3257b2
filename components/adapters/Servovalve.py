"""FMU adapter: servovalve (Kim & Chang 1992) -- physics in components.servovalve."""
from .base import HydroSlave as Fmi2Slave, Var
from .ports import CHAMBER_ORIFICE_OUTPUTS, publish_orifice
from ..servovalve import SPECS, Servovalve as Physics


class Servovalve(Fmi2Slave):
    description = ("Servovalve: first-order spool behind a VCCS, symmetric 4-way critical-centre orifice flow to "
                   "work ports A and B (Kim & Chang 1992)")
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = ("kim1992", "servovalve")
    INPUTS = (
        Var("u", "V", "command voltage to the VCCS"),
        Var("du_dt", "V/s", "rate of change of u over the step (0: command held, as from a sampled controller)"),
        Var("p_A", "Pa", "pressure at work port A (motor chamber A)"),
        Var("p_B", "Pa", "pressure at work port B (motor chamber B)"),
    )
    OUTPUTS = (
        Var("x_v", "A", "spool position as equivalent torque-motor current (x3 = x_v/K_v of the paper)"),
        Var("Q_A", "m3/s", "net flow into port A at p_A_lin"),
        Var("Q_B", "m3/s", "net flow into port B at p_B_lin"),
        Var("dQA_dpA", "m3/(s.Pa)", "slope dQ_A/dp_A (interface Jacobian)"),
        Var("dQB_dpB", "m3/(s.Pa)", "slope dQ_B/dp_B (interface Jacobian)"),
        Var("p_A_lin", "Pa", "port-A pressure at which Q_A was evaluated"),
        Var("p_B_lin", "Pa", "port-B pressure at which Q_B was evaluated"),
        Var("dQA_dt", "m3/s2", "rate of change of Q_A from the spool motion"),
        Var("dQB_dt", "m3/s2", "rate of change of Q_B from the spool motion"),
        Var("Q_L", "m3/s", "load flow (Q_A - Q_B)/2 (eq. 2 when p_A + p_B = P_s + P_T)"),
        Var("t_Q", "s", "time at which Q_A and Q_B were evaluated (end of the valve's last step)"),
        *CHAMBER_ORIFICE_OUTPUTS,
    )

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
        self.spool = self.physics.spool_step(self.spool, self.u, h, self.du_dt)
        self._publish(t + h)

    def internal_state(self):
        return [self.spool]

    def restore_internal(self, state):
        self.spool = state[0]
