"""FMU adapter: servovalve (Kim & Chang 1992) -- physics in components.servovalve."""
from .base import HydroSlave as Fmi2Slave, Var
from .ports import ORIFICE_OUTPUTS, publish_orifice
from ..servovalve import SPECS, Servovalve as Physics


class Servovalve(Fmi2Slave):
    description = "Servovalve: first-order spool behind a VCCS, 4-way critical-centre orifice flow (Kim & Chang 1992)"
    PARAMETERS = SPECS
    PHYSICS = Physics
    DEFAULTS = ("kim1992", "servovalve")
    INPUTS = (
        Var("u", "V", "command voltage to the VCCS"),
        Var("p_L", "Pa", "load pressure of the motor"),
        Var("du_dt", "V/s", "rate of change of u over the step (0: command held, as from a sampled controller)"),
    )
    OUTPUTS = (
        Var("x_v", "A", "spool position as equivalent torque-motor current (x3 = x_v/K_v of the paper)"),
        Var("Q_L", "m3/s", "load flow at p_lin"),
        Var("dQ_dp", "m3/(s.Pa)", "slope dQ_L/dP_L (interface Jacobian)"),
        Var("p_lin", "Pa", "load pressure at which Q_L was evaluated"),
        Var("dQ_dt", "m3/s2", "rate of change of Q_L from the spool motion"),
        Var("t_Q", "s", "time at which Q_L was evaluated (end of the valve's last step)"),
        *ORIFICE_OUTPUTS,
    )

    def build(self, params):
        self.physics = Physics(params)
        self.spool = params.initial_spool
        self._publish(self.fmu_time)

    def _publish(self, t_q):
        self.t_Q = t_q
        port = self.physics.port(self.spool, self.u, self.p_L)
        self.x_v = self.spool
        self.Q_L, self.dQ_dp, self.p_lin, self.dQ_dt = port.q, port.dq_dp, port.p_lin, port.dq_dt
        publish_orifice(self, port)

    def advance(self, t, h):
        self.spool = self.physics.spool_step(self.spool, self.u, h, self.du_dt)
        self._publish(t + h)

    def internal_state(self):
        return [self.spool]

    def restore_internal(self, state):
        self.spool = state[0]
