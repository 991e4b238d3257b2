"""Stability of Cho's sampled P force loop: the co-simulation against the same loop as one ODE.

The one-ODE loop is :mod:`scenarios.reference`: the same nonlinear equations and parameters, the controller
sampled with a zero-order hold at its own period, Radau between samples.  Both are judged by the same rule
as the ``cho_kp`` sweep: a run is unstable if the force stops being finite, exceeds
:data:`DIVERGED_FACTOR` times the reference, swings beyond 100 % overshoot (into the end stops) or its
oscillation still grows at the end (:func:`tail_growth` above :data:`GROWTH_LIMIT`).
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..catalogue import resolve_scenario
from ..reference import simulate_reference
from ..run import simulate

#: last-tenth over previous-tenth peak-to-peak of the force above which the run counts as unstable
GROWTH_LIMIT = 1.05
#: |F| beyond this many times the reference: diverged (the one-ODE run stops there)
DIVERGED_FACTOR = 20.0
#: relative width to which :func:`boundary` brackets the stability limit
BOUNDARY_REL = 0.01


def tail_growth(f: np.ndarray) -> float:
    """Peak-to-peak of the last tenth of ``f`` over that of the tenth before it."""
    n10 = max(2, f.size // 10)
    prev, last = np.ptp(f[-2 * n10:-n10]), np.ptp(f[-n10:])
    return float(last / prev) if prev > 0 else (math.inf if last > 0 else 1.0)


def unstable(f: np.ndarray, reference: float) -> bool:
    """The ``cho_kp`` rule on a force trace (NaN rows: a run stopped on divergence)."""
    if not np.all(np.isfinite(f)) or np.max(np.abs(f)) > DIVERGED_FACTOR * abs(reference):
        return True
    overshoot = (np.max(f) - f[-1]) / abs(f[-1]) if f[-1] else math.inf
    return bool(overshoot > 1.0 or tail_growth(f) > GROWTH_LIMIT)


def cosim_unstable(kp: float, base: dict, fmu_dir=None) -> bool:
    r = simulate(resolve_scenario("force_p_control", dict(base, Kp=kp)), fmu_dir)
    return (not r.ok) or unstable(r["cylinder.F"], base["reference"])


def ode_unstable(kp: float, base: dict) -> bool:
    res = simulate_reference(resolve_scenario("force_p_control", dict(base, Kp=kp)),
                             limits={"cylinder.F": DIVERGED_FACTOR * abs(base["reference"])})
    return res.stopped_at is not None or unstable(res.signals["cylinder.F"], base["reference"])


def boundary(is_unstable: Callable[[float], bool], stable_k: float, unstable_k: float,
             rel: float = BOUNDARY_REL) -> tuple[float, float]:
    """Bisect (geometrically) a bracket ``stable_k < K < unstable_k`` of the stability limit to ``rel``."""
    if is_unstable(stable_k) or not is_unstable(unstable_k):
        raise ValueError(f"K_p = {stable_k:g} .. {unstable_k:g} V/N does not bracket the stability limit")
    lo, hi = stable_k, unstable_k
    while hi / lo > 1.0 + rel:
        mid = math.sqrt(lo * hi)
        lo, hi = (lo, mid) if is_unstable(mid) else (mid, hi)
    return lo, hi
