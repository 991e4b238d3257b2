"""FMU adapter: translational load (Cho 2001 load spring) -- physics in components.loads."""
from .base import HydroSlave as Fmi2Slave, Var
from ..loads import TRANSLATIONAL_SPECS, TranslationalLoad as Physics


class TranslationalLoad(Fmi2Slave):
    description = "Spring-damper-mass load rigidly attached to a piston; reports force and impedance"
    PARAMETERS = TRANSLATIONAL_SPECS
    PHYSICS = Physics
    DEFAULTS = ("cho2001", "translational_load")
    INPUTS = (
        Var("y", "m", "piston position"),
        Var("v", "m/s", "piston velocity"),
        Var("F_ext", "N", "external force added to the load reaction"),
        Var("dFext_dt", "N/s", "rate of F_ext over the step (0: held)"),
    )
    OUTPUTS = (
        Var("F_load", "N", "load force on the piston, positive opposing extension"),
        Var("k_load", "N/m", "load stiffness dF/dy"),
        Var("b_load", "N.s/m", "load damping dF/dv"),
        Var("m_load", "kg", "load mass"),
        Var("y_lin", "m", "position at which F_load was evaluated"),
        Var("v_lin", "m/s", "velocity at which F_load was evaluated"),
        Var("dF_dt", "N/s", "rate of F_load at fixed motion over the step (the external force's ramp)"),
        Var("t_F", "s", "time at which F_load was evaluated (end of the load's last step: F_ext ramped on by "
                        "dFext_dt over it)"),
    )

    def build(self, params):
        self.physics = Physics(params)
        self._publish(self.fmu_time, 0.0)

    def _publish(self, t, ahead):
        port = self.physics.port(self.y, self.v, self.F_ext, self.dFext_dt, ahead)
        self.F_load, self.k_load, self.b_load, self.m_load = port.force, port.stiffness, port.damping, port.mass
        self.y_lin, self.v_lin, self.dF_dt = port.y_lin, port.v_lin, port.dforce_dt
        self.t_F = t + ahead

    def advance(self, t, h):
        self._publish(t, h)
