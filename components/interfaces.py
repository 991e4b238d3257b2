"""Connectors between the components: signals, sign conventions and the coupling.

The systems are cut into FMUs at their hydraulic and mechanical ports.  A plain
zero-order-hold exchange of values across a stiff hydraulic port diverges or is
inaccurate at the papers' step sizes (docs/design-of-the-cut.md), so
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
the valve's response to the same step's command (:func:`evaluation_offset`).  A translational load's port
carries ``t_F`` in the same way, the time its force was evaluated (its external force ramped to the end of
its step): a receiver stepping in the same Jacobi sweep then reads the force ramp without a step's delay.  This is the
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
    #: orifice form, exact for the metering edges at any receiving pressure (``orifice = 1``)::
    #:
    #:     Q(p, tau) = [k_s]+ g(p_s - p) - [k_t]+ g(p - p_t),   k(tau) = k + dk/dt (tau - tau_lin)
    #:
    #: ``[k]+ = max(k, 0)`` (a closing edge stays closed, a crossing spool opens the other edge), ``g``
    #: the orifice law of :func:`components.hydraulics.orifice_flow` with transition pressure ``p_tr``.
    #: ``orifice = 0`` (a host that connects only the linear fields): the linear form above.
    k_s: float = 0.0      #: supply-edge coefficient [m^3/(s*sqrt(Pa))] (may be negative: closed)
    dks_dt: float = 0.0   #: its rate [m^3/(s^2*sqrt(Pa))]
    p_s: float = 0.0      #: pressure behind the supply edge [Pa]
    k_t: float = 0.0      #: tank-edge coefficient [m^3/(s*sqrt(Pa))]
    dkt_dt: float = 0.0   #: its rate [m^3/(s^2*sqrt(Pa))]
    p_t: float = 0.0      #: pressure behind the tank edge [Pa]
    p_tr: float = 1.0     #: transition pressure of ``g`` [Pa]
    orifice: float = 0.0  #: 1: the orifice form; 0: the linear form

    def _edges(self, tau: float) -> tuple[float, float]:
        dt = tau - self.tau_lin
        return max(self.k_s + self.dks_dt * dt, 0.0), max(self.k_t + self.dkt_dt * dt, 0.0)

    def flow(self, p: float, tau: float) -> float:
        """Flow at receiving pressure ``p``, ``tau`` from the start of the receiver's step: the orifice form if
        ``orifice`` is set, else ``q + dq/dp (p - p_lin) + dq/dt (tau - tau_lin)``."""
        if self.orifice:
            ks, kt = self._edges(tau)
            r2 = self.p_tr * self.p_tr
            ds, dt = self.p_s - p, p - self.p_t
            return ks * ds * (ds * ds + r2) ** -0.25 - kt * dt * (dt * dt + r2) ** -0.25
        return self.q + self.dq_dp * (p - self.p_lin) + self.dq_dt * (tau - self.tau_lin)

    def slope(self, p: float, tau: float) -> float:
        """``dQ/dp`` at ``(p, tau)``."""
        if self.orifice:
            ks, kt = self._edges(tau)
            r2 = self.p_tr * self.p_tr
            ds, dt = self.p_s - p, p - self.p_t
            gs = (0.5 * ds * ds + r2) * (ds * ds + r2) ** -1.25
            gt = (0.5 * dt * dt + r2) * (dt * dt + r2) ** -1.25
            return -ks * gs - kt * gt
        return self.dq_dp

    def rate(self, p: float, tau: float) -> float:
        """``dQ/dtau`` at ``(p, tau)``."""
        if self.orifice:
            dt = tau - self.tau_lin
            r2 = self.p_tr * self.p_tr
            ds, dtk = self.p_s - p, p - self.p_t
            rs = self.dks_dt if self.k_s + self.dks_dt * dt > 0.0 else 0.0
            rt = self.dkt_dt if self.k_t + self.dkt_dt * dt > 0.0 else 0.0
            return rs * ds * (ds * ds + r2) ** -0.25 - rt * dtk * (dtk * dtk + r2) ** -0.25
        return self.dq_dt


@dataclass(frozen=True)
class ValveFlows:
    """Net chamber flows of a 4-way valve at one spool position and chamber pressures, with their slopes."""

    q_a: float        #: net flow into chamber A [m^3/s]
    q_b: float        #: net flow into chamber B [m^3/s]
    dq_a_dp_a: float  #: dQ_A/dp_A [m^3/(s*Pa)] (<= 0)
    dq_b_dp_b: float  #: dQ_B/dp_B [m^3/(s*Pa)] (<= 0)
    dq_a_dx: float    #: dQ_A/dx (x the spool state: x_s [m] -> m^2/s, x_v [A] -> m^3/(s*A))
    dq_b_dx: float    #: dQ_B/dx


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
    dforce_dt: float = 0.0  #: rate of the force at fixed motion (an external force ramping) [N/s]
    #: when ``force`` was evaluated, from the start of the receiver's step [s] (``t_F``, as ``t_Q`` of a
    #: flow port: a load that steps before its receiver evaluates at the end of the step)
    tau_lin: float = 0.0

    def force_at(self, y: float, v: float, tau: float = 0.0) -> float:
        """Load force without the inertial term ``m*a``, ``tau`` from the start of the receiver's step::

            F = F_lin + k (y - y_lin) + b (v - v_lin) + dF/dt (tau - tau_lin)
        """
        return (self.force + self.stiffness * (y - self.y_lin) + self.damping * (v - self.v_lin)
                + self.dforce_dt * (tau - self.tau_lin))


@dataclass
class RotationalLoadPort:
    """Linearised reaction of a rigidly attached rotational load."""

    torque: float = 0.0   #: load torque at omega_lin [N*m], positive opposing rotation
    damping: float = 0.0  #: dT/domega [N*m*s/rad]
    inertia: float = 0.0  #: inertia turning with the shaft [kg*m^2]
    omega_lin: float = 0.0  #: speed at which ``torque`` was evaluated [rad/s]

    def torque_at(self, omega: float) -> float:
        return self.torque + self.damping * (omega - self.omega_lin)
