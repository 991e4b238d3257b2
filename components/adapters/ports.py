"""The orifice form of a hydraulic port as FMU variables (see :class:`components.interfaces.FlowPort`).

A valve publishes the metering edges of its work ports A and B (``CHAMBER_ORIFICE_OUTPUTS`` of :mod:`components.registry`) and the receiver
evaluates them at its own pressure inside its step: exact where a linearised flow is not (near the supply
or tank pressure, where the orifice law bends sharply).  ``orifice = 0`` (not connected): the receiver uses
the linear fields ``Q``, ``dQ/dp``, ``dQ/dt``.
"""
from ..interfaces import FlowPort
from ..registry import CHAMBER_ORIFICE_INPUTS, CHAMBER_ORIFICE_OUTPUTS  # noqa: F401  (defined once there)


def publish_orifice(slave, port: FlowPort, suffix: str = "", shared: bool = True) -> None:
    """Set the orifice-form outputs of ``slave`` from ``port``."""
    setattr(slave, f"kS{suffix}", port.k_s)
    setattr(slave, f"dkS{suffix}_dt", port.dks_dt)
    setattr(slave, f"kT{suffix}", port.k_t)
    setattr(slave, f"dkT{suffix}_dt", port.dkt_dt)
    if shared:
        slave.pS, slave.pT, slave.p_tr, slave.orifice = port.p_s, port.p_t, port.p_tr, port.orifice


def orifice_fields(slave, suffix: str = "") -> dict:
    """``FlowPort`` keyword arguments from the orifice-form inputs of ``slave``."""
    return dict(k_s=getattr(slave, f"kS{suffix}"), dks_dt=getattr(slave, f"dkS{suffix}_dt"), p_s=slave.pS,
                k_t=getattr(slave, f"kT{suffix}"), dkt_dt=getattr(slave, f"dkT{suffix}_dt"), p_t=slave.pT,
                p_tr=slave.p_tr, orifice=slave.orifice)
