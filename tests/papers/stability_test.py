"""The co-simulated stability boundary of Cho's sampled P force loop against the same loop as one ODE."""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.papers.stability import boundary, cosim_unstable, ode_unstable, tail_growth, unstable
from scenarios.papers.studies import CHO_KP

BASE = CHO_KP["base"]


@pytest.mark.parametrize("rate, expected", [(-20.0, False), (0.0, False), (20.0, True)])
def test_rule_on_closed_form_oscillations(rate, expected):
    """200 N plus a 2.3 kHz oscillation decaying, steady or growing as exp(rate t); steady counts as stable
    (growth exactly 1 is below the 1.05 limit)."""
    t = np.linspace(0, 0.2, 2001)
    f = 200.0 + 5.0 * np.exp(rate * t) * np.sin(2 * np.pi * 2300 * t + 0.3)
    assert unstable(f, 200.0) is expected
    assert tail_growth(f) == pytest.approx(np.exp(rate * 0.02), rel=0.05)


def test_rule_flags_divergence_and_end_stop_swings():
    t = np.linspace(0, 0.2, 2001)
    assert unstable(np.full_like(t, np.nan), 200.0)
    assert unstable(np.where(t < 0.1, 5000.0, 200.0), 200.0)          # beyond 20 x the reference
    assert unstable(np.where(t < 0.1, 450.0, 200.0), 200.0)           # more than 100 % overshoot


def test_boundary_bisects_a_known_limit():
    calls = []
    lo, hi = boundary(lambda k: calls.append(k) or k > 3.9, 3.0, 5.0, rel=0.01)
    assert lo <= 3.9 < hi and hi / lo <= 1.01 and len(calls) < 12
    with pytest.raises(ValueError):
        boundary(lambda k: k > 3.9, 4.0, 5.0)


def test_cosimulation_keeps_the_physics_margin(fmu_dir):
    """Stable at 3.5 V/N and unstable at 4.5 V/N, as the one-ODE loop (stable at 3.5, unstable at 4.0)."""
    assert not cosim_unstable(3.5, BASE, fmu_dir)
    assert cosim_unstable(4.5, BASE, fmu_dir)


@pytest.mark.slow
def test_cosimulated_limit_within_5_percent_of_the_one_ode_loop(fmu_dir):
    """Bisect the co-simulated limit K_c to 1 %; the one-ODE loop must be stable at K_c/1.05 (the
    co-simulation hides no real instability) and unstable at 1.05 K_c (it costs no more than 5 % margin)."""
    lo, hi = boundary(lambda k: cosim_unstable(k, BASE, fmu_dir), 3.0, 5.0)
    k_c = (lo * hi) ** 0.5
    assert not ode_unstable(k_c / 1.05, BASE)
    assert ode_unstable(k_c * 1.05, BASE)
