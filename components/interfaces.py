"""Connectors between the components: signals, sign conventions and the coupling.

The systems are cut into FMUs at their hydraulic and mechanical ports.  A plain
zero-order-hold exchange of values across a stiff hydraulic port diverges or is
inaccurate at the papers' step sizes (``shared/notes/coupling-study.md``), so
every port carries, besides the value, its **interface Jacobian**: the slope of
the value with respect to the variable the receiving side integrates, the
operating point at which value and slope were evaluated, and the rate of change
of the value in time.  The receiving FMU integrates its own states with the
linearised supply::

    Q(p, tau) = Q_lin + dQ/dp * (p - p_lin) + dQ/dt * tau        (hydraulic port)
    F(y, v, a) = F_lin + k (y - y_lin) + b (v - v_lin) + m a      (mechanical port)

``tau`` is the time since the start of the receiving FMU's step.  A valve's
port also carries ``t_Q``, the time its flow was evaluated; a receiver stepping
after it (Gauss-Seidel, valve first) reads the flow at that time and so gets
the valve's response to the same step's command (:func:`evaluation_offset`).  This is the
"valve passes its flow-pressure slope" coupling of the coupling study (stable
at every step size tried), generalised to the loads; for a linear load it is
exact.  A master that connects only the values (slopes left at their start
value 0) gets plain zero-order-hold exchange, which is still valid but needs
small steps.

Sign conventions
----------------
* Flows are positive **into** the receiving chamber or motor port A; load flow
  ``Q_L`` positive drives a motor/piston in the positive direction.
* Pressures are gauge pressures [Pa]; ``p_L = p_A - p_B``.
* Piston position ``y`` positive extends (chamber A grows); load force
  ``F_load`` is the force the load exerts on the piston, positive opposing
  extension.  Actuator force ``F = A_A p_A - A_B p_B - F_friction`` (Cho 3.3).
* Shaft speed ``omega`` positive with positive ``p_L``; load torque ``T_L``
  positive opposes positive rotation (Kim & Chang eq. 4).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass
class FlowPort:
    """Linearised flow supply to one chamber (or to a motor's load port)."""

    q: float = 0.0       #: flow at the operating point [m^3/s]
    dq_dp: float = 0.0   #: slope with respect to the receiving pressure [m^3/(s*Pa)]
    p_lin: float = 0.0   #: pressure at which ``q`` was evaluated [Pa]
    dq_dt: float = 0.0   #: rate of change of ``q`` [m^3/s^2]
    tau_lin: float = 0.0  #: when ``q`` was evaluated, from the start of the receiver's step [s]
    #: orifice form, exact for a metering edge at any receiving pressure: with ``sigma`` = +-1,
    #: ``Q(p, tau) = (k + dk/dt (tau - tau_lin)) g(p_o - sigma p)`` with the orifice law ``g`` of
    #: :func:`components.hydraulics.orifice_flow` and its transition pressure ``p_tr``; ``sigma = 0``
    #: (a host that connects only the linear fields): the linear form above.
    k: float = 0.0       #: orifice coefficient, signed with the flow direction [m^3/(s*sqrt(Pa))]
    dk_dt: float = 0.0   #: its rate from the spool motion [m^3/(s^2*sqrt(Pa))]
    p_o: float = 0.0     #: pressure drop across the edge at p = 0 [Pa]
    sigma: float = 0.0   #: sign of p in the drop; 0: linear form
    p_tr: float = 1.0    #: laminar/turbulent transition pressure of ``g`` [Pa]

    def flow(self, p: float, tau: float) -> float:
        """Flow at receiving pressure ``p``, ``tau`` from the start of the receiver's step: the orifice form if
        ``sigma`` is set, else ``q + dq/dp (p - p_lin) + dq/dt (tau - tau_lin)``."""
        if self.sigma:
            dp = self.p_o - self.sigma * p
            return (self.k + self.dk_dt * (tau - self.tau_lin)) * dp * (dp * dp + self.p_tr * self.p_tr) ** -0.25
        return self.q + self.dq_dp * (p - self.p_lin) + self.dq_dt * (tau - self.tau_lin)


def evaluation_offset(t_q: float, t: float, h: float) -> float:
    """``tau_lin`` of a port evaluated at time ``t_q``, for a receiver stepping from ``t`` by ``h`` [s].

    A valve that steps before its receiver (Gauss-Seidel) evaluates its flow at the end of the step,
    ``t_q = t + h``: the receiver then interpolates back over the step instead of extrapolating from
    ``t`` -- no exchange delay.  Under Jacobi, or with ``t_q`` not connected (start value 0),
    ``t_q <= t`` and the offset is 0: the port is read as evaluated at the step start, as before.
    """
    return min(max(t_q - t, 0.0), h)


@dataclass
class TranslationalLoadPort:
    """Linearised reaction of a rigidly attached translational load."""

    force: float = 0.0      #: load force at (y_lin, v_lin) [N], positive opposing extension
    stiffness: float = 0.0  #: dF/dy [N/m]
    damping: float = 0.0    #: dF/dv [N*s/m]
    mass: float = 0.0       #: mass moved with the piston [kg]
    y_lin: float = 0.0      #: position at which ``force`` was evaluated [m]
    v_lin: float = 0.0      #: velocity at which ``force`` was evaluated [m/s]

    def force_at(self, y: float, v: float) -> float:
        """Load force without the inertial term ``m*a``."""
        return self.force + self.stiffness * (y - self.y_lin) + self.damping * (v - self.v_lin)


@dataclass
class RotationalLoadPort:
    """Linearised reaction of a rigidly attached rotational load."""

    torque: float = 0.0   #: load torque at omega_lin [N*m], positive opposing rotation
    damping: float = 0.0  #: dT/domega [N*m*s/rad]
    inertia: float = 0.0  #: inertia turning with the shaft [kg*m^2]
    omega_lin: float = 0.0  #: speed at which ``torque`` was evaluated [rad/s]

    def torque_at(self, omega: float) -> float:
        return self.torque + self.damping * (omega - self.omega_lin)
