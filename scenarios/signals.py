"""Input signals of an experiment, evaluated at communication points.

Kinds (all times in s, values in the unit of the target input; the time functions are
:mod:`components.sources`, shared with the SignalSource FMU):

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

from components.sources import signal as time_function, signal_rate

from .model import ScenarioError, Signal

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
    return _make(signal, rate=False)


def make_signal_rate(signal: Signal) -> Callable[[float], float]:
    """Return ``df/dt`` from the right (``components.sources.signal_rate``; tables: the slope of the segment
    that starts at or before ``t``), for an input's rate companion."""
    return _make(signal, rate=True)


def _make(signal: Signal, rate: bool) -> Callable[[float], float]:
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

    if kind != "table":
        names = {"constant": ("value",), "step": ("time", "initial", "final"),
                 "ramp": ("start", "initial", "rate", "stop"),
                 "sine": ("amplitude", "frequency", "offset", "phase", "start"),
                 "step_or_sine": ("amplitude", "frequency", "time")}[kind]
        return (signal_rate if rate else time_function)(kind, **{k: num(k) for k in names if k in a})
    times = np.asarray(a["times"], dtype=float)
    values = np.asarray(a["values"], dtype=float)
    if times.ndim != 1 or times.shape != values.shape or times.size < 1 or np.any(np.diff(times) < 0):
        raise ScenarioError("signal 'table' needs equally long times/values with non-decreasing times")
    if rate:
        slopes = np.append(np.diff(values) / np.where(np.diff(times) > 0, np.diff(times), np.inf), 0.0)

        def table_rate(t: float) -> float:
            i = int(np.searchsorted(times, t, side="right")) - 1
            return float(slopes[i]) if 0 <= i < times.size else 0.0
        return table_rate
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
