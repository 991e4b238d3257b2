"""Hooks of the Kim & Chang (1992) velocity loop (``velocity_step``'s ``[hooks]``; see :mod:`scenarios.hooks`).

* :func:`derived` -- the ideal responses as columns: ``itae.omega``, the continuous ITAE prototype (eq. 37) for
  the reference step, and ``ideal.omega``, the sampled design on its own model
  (:func:`components.kim_controller.ideal_response`);
* :func:`metrics` -- with a load torque: the overshoot before the load acts, the load dip, the recovery time
  and the error at 0.9 s (:func:`scenarios.papers.reproduce_kim.step_metrics`);
* :func:`plot` -- both ideal responses in the speed panel.
"""
from __future__ import annotations

import math

import numpy as np

#: the derived columns, their units and their labels in the plot
DERIVED = {"itae.omega": ("rad/s", "ITAE (continuous)"), "ideal.omega": ("rad/s", "design on exact model")}
SPEED = "motor.omega"
#: (controller parameters, time grid) -> the ITAE and ideal responses to a unit reference step
_UNIT_RESPONSES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def itae_response(t: np.ndarray, reference: float, omega: float) -> np.ndarray:
    """Step response of the 3rd-order ITAE prototype (Kim & Chang eq. 37) to ``reference``.

    ``omega^3 / (s^3 + 1.75 omega s^2 + 2.15 omega^2 s + omega^3)`` by partial fractions of ``G(s)/s`` (simple
    poles): ``y = 1 + sum_i omega^3 / (p_i prod_{j != i} (p_i - p_j)) exp(p_i t)``.  numpy only -- importing
    python-control here cost a sweep worker 2 s of warm-up."""
    poles = np.roots([1.0, 1.75 * omega, 2.15 * omega ** 2, omega ** 3])
    tau = np.asarray(t, dtype=float) - float(np.asarray(t).ravel()[0])
    y = np.ones_like(tau, dtype=complex)
    for i, p in enumerate(poles):
        others = np.prod([p - q for j, q in enumerate(poles) if j != i])
        y += omega ** 3 / (p * others) * np.exp(p * tau)
    return reference * y.real


def derived(resolved, result):
    """``itae.omega`` and ``ideal.omega`` for the run's reference step (a run of fewer than two rows: none)."""
    if "reference" not in resolved.values or result.signals.size < 2:
        return result
    from components.kim_controller import StateFeedback, ideal_response

    from ..reference import component_parameters

    params = component_parameters(resolved, "controller")
    sig = result.signals
    names = list(sig.dtype.names) + list(DERIVED)
    out = np.zeros(sig.shape, dtype=[(n, "f8") for n in names])
    for n in sig.dtype.names:
        out[n] = sig[n]
    r = resolved.values["reference"]
    # both responses start at rest and are linear in the reference: one unit response per controller and
    # time grid, scaled (a sweep over the reference computes them once, not per run)
    key = (tuple(params.items()), sig["time"].tobytes())
    unit = _UNIT_RESPONSES.get(key)
    if unit is None:
        if len(_UNIT_RESPONSES) >= 16:
            _UNIT_RESPONSES.clear()
        unit = _UNIT_RESPONSES[key] = (itae_response(sig["time"], 1.0, params.omega_c),
                                       ideal_response(StateFeedback(params), 1.0, sig["time"]))
    out["itae.omega"] = r * unit[0]
    out["ideal.omega"] = r * unit[1]
    result.signals = out
    result.units.update({n: unit for n, (unit, _) in DERIVED.items()})
    return result


def metrics(resolved, result, generic: dict) -> dict:
    """The generic metrics and, with a load torque, the overshoot before the load acts (the generic one is
    over the whole run), ``load_dip``, ``recovery_s`` (NaN: not back within 2 % before the load is removed)
    and ``ss_error_0p9s``."""
    from .reproduce_kim import Run, step_metrics

    m = dict(generic)
    v = resolved.values
    if not v.get("load_torque"):
        return m
    sig = result.signals
    t, w = sig["time"], sig[SPEED]
    r = float(sig["controller.r"][-1])
    if r:
        before = t < v.get("load_on", math.inf)
        if not before.any():                 # the load acts from the start: the whole run
            before = np.ones_like(t, bool)
        m["overshoot_pct"] = float(100 * max(0.0, (np.max(w[before]) - r) / abs(r)))
    run = Run("sweep", "", "", v["reference"], v["load_torque"], v["load_on"], v["load_off"])
    km = step_metrics(t, w, sig["itae.omega"], run, sig["ideal.omega"])
    m["load_dip"] = km["load_dip"] if km["load_dip"] is not None else math.nan
    m["recovery_s"] = km["recovery_s"] if km["recovery_s"] is not None else math.nan
    m["ss_error_0p9s"] = km["ss_error_0p9s"]
    return m


def plot(ax, column: str, result, scale: float) -> None:
    """The ITAE prototype and the design's ideal response over the speed."""
    if column != SPEED:
        return
    extra = [c for c in DERIVED if c in result.signals.dtype.names]
    for c in extra:
        ax.plot(result.time, result[c] * scale, "--", lw=0.9, label=DERIVED[c][1])
    if extra:
        ax.legend(loc="lower right")
