"""What a sweep records of one run: generic metrics of the headline signals, then the scenario's own.

:func:`generic_metrics` knows no scenario: for every headline signal its final and largest value, the growth of
the oscillation of the first headline signal at the end of the run and, if the run records the reference of
its loop's controller (:data:`REFERENCE`), how the first headline signal tracks it (steady-state error,
overshoot, settled).  The experiment file orders its headline signals so that the first is the one the loop
controls.  A scenario's ``metrics`` hook (:mod:`scenarios.hooks`) gets these and returns what is recorded.
"""
from __future__ import annotations

import math

import numpy as np

from ..hooks import hook

#: the recorded column taken as the loop's reference, by the project's naming (every controller FMU's
#: reference input is ``r``, and the experiment files name the controller instance ``controller``)
REFERENCE = "controller.r"
#: the tail of a run over which "settled" is judged [s], and the band [share of the reference]
SETTLE_WINDOW_S = 0.05
SETTLE_BAND = 0.01


def tail_growth(y: np.ndarray) -> float:
    """Peak-to-peak of the last tenth of ``y`` over that of the tenth before it: > 1 means the oscillation
    still grows (unstable)."""
    n10 = max(2, y.size // 10)
    prev, last = np.ptp(y[-2 * n10:-n10]), np.ptp(y[-n10:])
    return float(last / prev) if prev > 0 else (math.inf if last > 0 else 1.0)


def tracking_metrics(t: np.ndarray, y: np.ndarray, r: float) -> dict[str, float]:
    """``steady_state_error`` ((r - y_end)/r), ``overshoot_pct`` (largest excess over r, % of |r|) and
    ``settled`` (1.0 if the peak-to-peak of the last :data:`SETTLE_WINDOW_S` is below :data:`SETTLE_BAND`
    of |r|) of ``y`` against a reference that ends at ``r``; nothing for ``r = 0``."""
    if not r:
        return {}
    tail = t >= t[-1] - SETTLE_WINDOW_S
    return dict(steady_state_error=float((r - y[-1]) / r),
                overshoot_pct=float(100 * max(0.0, (np.max(y) - r) / abs(r))),
                settled=float(np.ptp(y[tail]) < SETTLE_BAND * abs(r)))


def generic_metrics(resolved, result) -> dict[str, float]:
    """``<signal>.final`` and ``<signal>.max`` of every headline signal, ``tail_growth`` of the first and, with
    a recorded :data:`REFERENCE`, its :func:`tracking_metrics`."""
    m: dict[str, float] = {}
    sig = result.signals
    headline = resolved.experiment.headline
    for col in headline:
        v = sig[col]
        m[f"{col}.final"] = float(v[-1])
        m[f"{col}.max"] = float(np.max(v))
    if not headline:
        return m
    y = sig[headline[0]]
    m["tail_growth"] = tail_growth(y)
    if REFERENCE in sig.dtype.names:
        m.update(tracking_metrics(sig["time"], y, float(sig[REFERENCE][-1])))
    return m


def scenario_metrics(name: str, resolved, result) -> dict[str, float]:
    """Metrics of one run: :func:`generic_metrics`, passed through the scenario's ``metrics`` hook if it has
    one.  ``name``: the scenario's name (kept for the callers; the hook is found from ``resolved``)."""
    m = generic_metrics(resolved, result)
    fn = hook(resolved.scenario, "metrics")
    return dict(fn(resolved, result, m)) if fn is not None else m
