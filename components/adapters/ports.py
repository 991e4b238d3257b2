"""The orifice form of a hydraulic port as FMU variables (see :class:`components.interfaces.FlowPort`).

A valve publishes the metering edges of its work ports A and B (``CHAMBER_ORIFICE_OUTPUTS`` of :mod:`components.registry`) and the receiver
evaluates them at its own pressure inside its step: exact where a linearised flow is not (near the supply
or tank pressure, where the orifice law bends sharply).  ``orifice = 0`` (not connected): the receiver uses
the linear fields ``Q``, ``dQ/dp``, ``dQ/dt``.
"""
import operator

from ..interfaces import FlowPort
from ..registry import CHAMBER_ORIFICE_INPUTS, CHAMBER_ORIFICE_OUTPUTS  # noqa: F401  (defined once there)

#: per port suffix: the variables of its edges (supply coefficient and rate, tank coefficient and rate)
_EDGES = {s: (f"kS{s}", f"dkS{s}_dt", f"kT{s}", f"dkT{s}_dt") for s in ("", "A", "B")}
#: per port suffix: the variables that make its FlowPort, in FlowPort's field order (``tau_lin`` apart)
_LINEAR = {"A": ("Q_A", "dQA_dpA", "p_A_lin", "dQA_dt"), "B": ("Q_B", "dQB_dpB", "p_B_lin", "dQB_dt")}
_PORT_FIELDS = {s: operator.attrgetter(*_LINEAR[s], _EDGES[s][0], _EDGES[s][1], "pS", _EDGES[s][2], _EDGES[s][3], "pT",
                                       "p_tr", "orifice") for s in _LINEAR}


def port_field_names(suffix: str) -> tuple[str, ...]:
    """The names of the inputs :func:`port_fields` reads for chamber port ``suffix``, in its order."""
    ks, dks, kt, dkt = _EDGES[suffix]
    return (*_LINEAR[suffix], ks, dks, "pS", kt, dkt, "pT", "p_tr", "orifice")


def publish_orifice(slave, port: FlowPort, suffix: str = "", shared: bool = True) -> None:
    """Set the orifice-form outputs of ``slave`` from ``port``."""
    ks, dks, kt, dkt = _EDGES[suffix]
    d = slave.__dict__
    d[ks], d[dks], d[kt], d[dkt] = port.k_s, port.dks_dt, port.k_t, port.dkt_dt
    if shared:
        slave.pS, slave.pT, slave.p_tr, slave.orifice = port.p_s, port.p_t, port.p_tr, port.orifice


def port_fields(slave, suffix: str) -> tuple:
    """The inputs of chamber port ``suffix`` of ``slave`` in FlowPort's field order, ``tau_lin`` left out."""
    return _PORT_FIELDS[suffix](slave)


def chamber_port(slave, suffix: str, tau_lin: float) -> FlowPort:
    """The :class:`FlowPort` of chamber ``suffix`` (``"A"`` or ``"B"``) from the inputs of ``slave``: its
    linear fields ``Q``, ``dQ/dp``, ``p_lin``, ``dQ/dt``, the flow's evaluation offset ``tau_lin`` into the
    step and the orifice form of its edges."""
    q, dq_dp, p_lin, dq_dt, *edges = _PORT_FIELDS[suffix](slave)
    return FlowPort(q, dq_dp, p_lin, dq_dt, tau_lin, *edges)
