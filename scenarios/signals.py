"""Input signals of an experiment, evaluated at communication points.

Kinds (all times in s, values in the unit of the target input):

* ``constant``: ``value``
* ``step``: ``initial`` before ``time``, ``final`` from ``time`` on
* ``ramp``: ``initial`` until ``start``, then slope ``rate`` [unit/s] until ``stop``
* ``sine``: ``offset + amplitude*sin(2*pi*frequency*(t - start) + phase)`` for ``t >= start``
  (``offset`` before)
* ``step_or_sine``: ``amplitude`` step at ``time`` (default 0) if ``frequency`` is 0, else a sine
  ``amplitude*sin(2*pi*frequency*(t - time))`` from ``time`` on
* ``table``: piecewise-linear through ``times``/``values`` (held beyond the ends)
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from .model import ScenarioError, Signal

#: a time within this of a switching instant counts as at it [s]
TIME_TOLERANCE = 1e-9

_REQUIRED = {
    "constant": ("value",),
    "step": ("time", "initial", "final"),
    "ramp": ("start", "initial", "rate"),
    "sine": ("amplitude", "frequency"),
    "step_or_sine": ("amplitude", "frequency"),
    "table": ("times", "values"),
}


def make_signal(signal: Signal) -> Callable[[float], float]:
    """Return ``f(t)`` for a signal, checking its arguments."""
    kind, a = signal.kind, dict(signal.args)
    if kind not in _REQUIRED:
        raise ScenarioError(f"unknown signal type {kind!r}; valid: {', '.join(_REQUIRED)}")
    missing = [k for k in _REQUIRED[kind] if k not in a]
    if missing:
        raise ScenarioError(f"signal {kind!r} needs {', '.join(missing)}")

    def num(key: str, default: float | None = None) -> float:
        value = a.get(key, default)
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ScenarioError(f"signal {kind!r}: {key} = {value!r} is not a number") from None
        if not math.isfinite(v):
            raise ScenarioError(f"signal {kind!r}: {key} = {v} is not finite")
        return v

    if kind == "constant":
        value = num("value")
        return lambda t: value
    if kind == "step":
        t0, y0, y1 = num("time"), num("initial"), num("final")
        return lambda t: y1 if t >= t0 - TIME_TOLERANCE else y0
    if kind == "ramp":
        start, y0, rate = num("start"), num("initial"), num("rate")
        stop = num("stop", math.inf) if "stop" in a else math.inf

        def ramp(t: float) -> float:
            return y0 + rate * (min(max(t, start), stop) - start)
        return ramp
    if kind == "sine":
        amp, freq = num("amplitude"), num("frequency")
        off, phase, start = num("offset", 0.0), num("phase", 0.0), num("start", 0.0)
        w = 2.0 * math.pi * freq

        def sine(t: float) -> float:
            if t < start - TIME_TOLERANCE:
                return off
            return off + amp * math.sin(w * (t - start) + phase)
        return sine
    if kind == "step_or_sine":
        amp, freq, t0 = num("amplitude"), num("frequency"), num("time", 0.0)
        if freq == 0.0:
            return lambda t: amp if t >= t0 - TIME_TOLERANCE else 0.0
        w = 2.0 * math.pi * freq
        return lambda t: amp * math.sin(w * (t - t0)) if t >= t0 - TIME_TOLERANCE else 0.0
    times = np.asarray(a["times"], dtype=float)
    values = np.asarray(a["values"], dtype=float)
    if times.ndim != 1 or times.shape != values.shape or times.size < 1 or np.any(np.diff(times) < 0):
        raise ScenarioError("signal 'table' needs equally long times/values with non-decreasing times")
    return lambda t: float(np.interp(t, times, values))


def resolve(args: dict[str, Any], values: dict[str, float]) -> dict[str, Any]:
    """Replace ``"$name"`` strings in signal arguments by scenario parameter values."""
    out = {}
    for key, value in args.items():
        if isinstance(value, str) and value.startswith("$"):
            name = value[1:]
            if name not in values:
                raise ScenarioError(f"signal argument {key} refers to unknown parameter {name!r}")
            out[key] = values[name]
        else:
            out[key] = value
    return out
