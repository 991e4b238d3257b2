"""The orifice form of a hydraulic port as FMU variables (see :class:`components.interfaces.FlowPort`).

A valve publishes the metering edges of its work ports A and B (``CHAMBER_ORIFICE_OUTPUTS``) and the receiver
evaluates them at its own pressure inside its step: exact where a linearised flow is not (near the supply
or tank pressure, where the orifice law bends sharply).  ``orifice = 0`` (not connected): the receiver uses
the linear fields ``Q``, ``dQ/dp``, ``dQ/dt``.
"""
from .base import Var
from ..interfaces import FlowPort

_EDGE = (("kS", "m3/(s.Pa0.5)", "orifice form: supply-edge coefficient C_d A sqrt(2/rho) (<= 0: closed)"),
         ("dkS_dt", "m3/(s2.Pa0.5)", "orifice form: rate of kS from the spool motion"),
         ("kT", "m3/(s.Pa0.5)", "orifice form: tank-edge coefficient (<= 0: closed)"),
         ("dkT_dt", "m3/(s2.Pa0.5)", "orifice form: rate of kT from the spool motion"))
_SHARED = (("pS", "Pa", "orifice form: pressure behind the supply edges (gauge)"),
           ("pT", "Pa", "orifice form: pressure behind the tank edges (gauge)"),
           ("p_tr", "Pa", "orifice form: transition pressure of the orifice law"),
           ("orifice", "1", "1: Q = [kS]+ g(pS - p) - [kT]+ g(p - pT) is published; 0: use the linear form"))


def _vars(suffixes: tuple[str, ...], receiving: bool) -> tuple[Var, ...]:
    out = [Var(f"{n}{s}" if n[0] == "k" else f"dk{n[2]}{s}_dt", u, d) for s in suffixes for n, u, d in _EDGE]
    for n, u, d in _SHARED:
        out.append(Var(n, u, d, 1.0, 1e-300) if (n == "p_tr" and receiving) else Var(n, u, d))
    return tuple(out)


CHAMBER_ORIFICE_OUTPUTS = _vars(("A", "B"), receiving=False)
CHAMBER_ORIFICE_INPUTS = _vars(("A", "B"), receiving=True)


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
