"""Signal sources: the time functions of the experiments, also packaged as an FMU (SignalSource).

Kinds (``kind`` parameter of the FMU, all times in s, values in the unit of the target):

0. ``constant``: ``value``
1. ``step``: ``initial`` before ``time``, ``final`` from ``time`` on
2. ``ramp``: ``initial`` until ``start``, then slope ``rate`` [unit/s] until ``stop``
3. ``sine``: ``offset + amplitude*sin(2*pi*frequency*(t - start) + phase)`` for ``t >= start`` (``offset`` before)
4. ``step_or_sine``: ``amplitude`` step at ``time`` if ``frequency`` is 0, else ``amplitude*sin(2*pi*frequency*(t - time))``
"""
from __future__ import annotations

import math
from typing import Callable

from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal

#: a time within this of a switching instant counts as at it [s]
TIME_TOLERANCE = 1e-9
KINDS = ("constant", "step", "ramp", "sine", "step_or_sine")

SPECS: tuple[ParamSpec, ...] = (
    ParamSpec("kind", "1", "0 constant, 1 step, 2 ramp, 3 sine, 4 step_or_sine", 0.0, 4.0),
    anyreal("value", "", "constant value"),
    anyreal("initial", "", "value before the step / ramp"),
    anyreal("final", "", "value after the step"),
    anyreal("time", "s", "time of the step"),
    anyreal("start", "s", "start of the ramp or sine"),
    anyreal("stop", "s", "end of the ramp"),
    anyreal("rate", "", "ramp slope (unit of the signal per second)"),
    anyreal("amplitude", "", "sine amplitude"),
    anyreal("frequency", "Hz", "sine frequency"),
    anyreal("offset", "", "sine offset"),
    anyreal("phase", "rad", "sine phase"),
)

DEFAULTS = dict(kind=0.0, value=0.0, initial=0.0, final=0.0, time=0.0, start=0.0, stop=1e300, rate=0.0,
                amplitude=0.0, frequency=0.0, offset=0.0, phase=0.0)


def angular_frequency(frequency: float) -> float:
    """``2 pi f`` [rad/s] of a sine of ``frequency`` [Hz], as every form of the sine computes it (the compiled
    step of the SignalSource FMU is handed this value)."""
    return 2.0 * math.pi * frequency


def signal(kind: str, **a: float) -> Callable[[float], float]:
    """``f(t)`` for a signal kind and its (already checked, numeric) arguments."""
    if kind == "constant":
        value = a["value"]
        return lambda t: value
    if kind == "step":
        t0, y0, y1 = a["time"], a["initial"], a["final"]
        return lambda t: y1 if t >= t0 - TIME_TOLERANCE else y0
    if kind == "ramp":
        start, y0, rate, stop = a["start"], a["initial"], a["rate"], a.get("stop", math.inf)
        return lambda t: y0 + rate * (min(max(t, start), stop) - start)
    if kind == "sine":
        amp, w = a["amplitude"], angular_frequency(a["frequency"])
        off, phase, start = a.get("offset", 0.0), a.get("phase", 0.0), a.get("start", 0.0)
        return lambda t: off if t < start - TIME_TOLERANCE else off + amp * math.sin(w * (t - start) + phase)
    if kind == "step_or_sine":
        amp, freq, t0 = a["amplitude"], a["frequency"], a.get("time", 0.0)
        if freq == 0.0:
            return lambda t: amp if t >= t0 - TIME_TOLERANCE else 0.0
        w = angular_frequency(freq)
        return lambda t: amp * math.sin(w * (t - t0)) if t >= t0 - TIME_TOLERANCE else 0.0
    raise ParameterError(f"unknown signal kind {kind!r}; valid: {', '.join(KINDS)}")


def signal_rate(kind: str, **a: float) -> Callable[[float], float]:
    """``df/dt`` from the right for a signal kind: what a receiver ramps its input with over a step that
    starts at ``t`` (0 across steps and outside ramps, so a step on a step boundary is not anticipated)."""
    if kind in ("constant", "step") or (kind == "step_or_sine" and a["frequency"] == 0.0):
        return lambda t: 0.0
    if kind == "ramp":
        start, rate, stop = a["start"], a["rate"], a.get("stop", math.inf)
        return lambda t: rate if start - TIME_TOLERANCE <= t < stop - TIME_TOLERANCE else 0.0
    if kind in ("sine", "step_or_sine"):
        amp, w = a["amplitude"], angular_frequency(a["frequency"])
        phase = a.get("phase", 0.0) if kind == "sine" else 0.0
        start = a.get("start", 0.0) if kind == "sine" else a.get("time", 0.0)
        return lambda t: 0.0 if t < start - TIME_TOLERANCE else amp * w * math.cos(w * (t - start) + phase)
    raise ParameterError(f"unknown signal kind {kind!r}; valid: {', '.join(KINDS)}")


def from_parameters(params: ParameterSet) -> Callable[[float], float]:
    """The FMU's signal from its parameters."""
    k = params.kind
    if k != int(k):
        raise ParameterError(f"source.kind = {k:g} is not one of {', '.join(f'{i} {n}' for i, n in enumerate(KINDS))}")
    return signal(KINDS[int(k)], **{s.name: params[s.name] for s in SPECS if s.name != "kind"})


def rate_from_parameters(params: ParameterSet) -> Callable[[float], float]:
    """The FMU's signal rate (:func:`signal_rate`) from its parameters."""
    from_parameters(params)                       # the same checks
    return signal_rate(KINDS[int(params.kind)], **{s.name: params[s.name] for s in SPECS if s.name != "kind"})
