"""Loads rigidly attached to an actuator: translational (Cho) and rotational (Kim & Chang).

Both are algebraic: they have no state of their own because they move with the
piston or the shaft.  Each reports its reaction and its impedance (stiffness,
damping, mass or inertia) through a port of :mod:`components.interfaces`, so
the actuator integrates the rigid assembly as one body.

Translational load (Cho eq. 2.13: the stiff load spring ``k_p``)::

    F_load = k_L (y - y_0) + b_L v + F_ext,   mass m_L moves with the piston

Rotational load (Kim & Chang eq. 4: ``T_L``)::

    T_L = T_profile(t) + T_ext + b_L omega,    inertia J_L turns with the shaft
    T_profile(t) = T_step for t_on <= t < t_off, else T_base
"""
from __future__ import annotations

from .interfaces import RotationalLoadPort, TranslationalLoadPort
from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal, nonnegative, paper_parameters

TRANSLATIONAL_SPECS: tuple[ParamSpec, ...] = (
    nonnegative("stiffness", "N/m", "load spring stiffness k_L"),
    nonnegative("damping", "N.s/m", "load viscous damping b_L"),
    nonnegative("mass", "kg", "load mass moving with the piston m_L"),
    anyreal("spring_origin", "m", "piston position at which the load spring is relaxed y_0"),
)

ROTATIONAL_SPECS: tuple[ParamSpec, ...] = (
    nonnegative("inertia", "kg.m2", "load inertia turning with the shaft J_L"),
    nonnegative("damping", "N.m.s/rad", "load viscous damping b_L"),
    anyreal("base_torque", "N.m", "load torque outside the step window T_base"),
    anyreal("step_torque", "N.m", "load torque inside the step window T_step"),
    nonnegative("step_on", "s", "start of the step window t_on"),
    nonnegative("step_off", "s", "end of the step window t_off"),
)

#: times closer than this to a switching instant count as at the instant [s]
TIME_TOLERANCE = 1e-9


def translational_defaults(**overrides: float) -> ParameterSet:
    return paper_parameters("cho2001", "translational_load", TRANSLATIONAL_SPECS, **overrides)


def rotational_defaults(**overrides: float) -> ParameterSet:
    return paper_parameters("kim1992", "rotational_load", ROTATIONAL_SPECS, **overrides)


class TranslationalLoad:
    """Spring-damper-mass load on a piston."""

    def __init__(self, params: ParameterSet):
        self.params = params
        self.k, self.b, self.m, self.y0 = params.stiffness, params.damping, params.mass, params.spring_origin

    def force(self, y: float, v: float, f_ext: float = 0.0) -> float:
        """Load force on the piston [N], positive opposing extension."""
        return self.k * (y - self.y0) + self.b * v + f_ext

    def port(self, y: float, v: float, f_ext: float = 0.0, df_ext_dt: float = 0.0,
             ahead: float = 0.0) -> TranslationalLoadPort:
        """Linearised reaction at ``(y, v)``; ``df_ext_dt`` ramps the external force over the receiver's step.
        ``ahead`` [s]: the force is evaluated that long after the time of ``f_ext``, the external force
        ramped on to it, ``F_ext + dF_ext/dt * ahead`` (the motion stays at ``(y, v)``: the receiver
        corrects for it with the stiffness and damping)."""
        return TranslationalLoadPort(self.force(y, v, f_ext + df_ext_dt * ahead), self.k, self.b, self.m, y, v,
                                     df_ext_dt)


class RotationalLoad:
    """Inertia with a (step-profile or external) load torque and viscous damping."""

    def __init__(self, params: ParameterSet):
        if params.step_off < params.step_on:
            raise ParameterError(
                f"rotational_load.step_off = {params.step_off:g} s is before step_on = {params.step_on:g} s")
        self.params = params
        self.j, self.b = params.inertia, params.damping
        # the step's switching instants (TIME_TOLERANCE early: an instant on the exchange grid switches there)
        self._on, self._off = params.step_on - TIME_TOLERANCE, params.step_off - TIME_TOLERANCE
        self._step_torque, self._base_torque = params.step_torque, params.base_torque

    def profile(self, t: float) -> float:
        """Step-profile torque [N*m]: ``T_step`` on ``[t_on, t_off)``, else ``T_base``."""
        return self._step_torque if self._on <= t < self._off else self._base_torque

    def torque(self, t: float, omega: float, t_ext: float = 0.0) -> float:
        """Load torque [N*m] opposing positive rotation, Kim & Chang eq. (4)."""
        return self.profile(t) + t_ext + self.b * omega

    def port(self, t: float, omega: float, t_ext: float = 0.0) -> RotationalLoadPort:
        return RotationalLoadPort(self.torque(t, omega, t_ext), self.b, self.j, omega)
