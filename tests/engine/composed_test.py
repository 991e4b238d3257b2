"""The scenarios built only from ports (position_servo, ppcv_motor, ppcv_motor_open_loop) against the one-ODE
reference of the same circuit: within 0.1 % of range at the default step, within 1 % at ten times it, and no
divergence for any communication step from 1e-5 s to 5e-3 s (issue 21's three bounds)."""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.catalogue import resolve_scenario
from scenarios.reference import simulate_reference
from scenarios.run import simulate

COMPOSED = ["position_servo", "ppcv_motor", "ppcv_motor_open_loop"]


def errors(name, overrides, fmu_dir, ref_overrides=None):
    """Max error / range of every headline signal against the one-ODE reference, and the run."""
    rs = resolve_scenario(name, overrides)
    result = simulate(rs, fmu_dir)
    assert result.ok, result.error
    ref = simulate_reference(resolve_scenario(name, ref_overrides if ref_overrides is not None else overrides))
    out = {}
    for col in rs.experiment.headline:
        b = np.interp(result.time, ref.signals["time"], ref.signals[col])
        rng = np.ptp(ref.signals[col])
        out[col] = float(np.max(np.abs(result[col] - b)) / rng)
    return out, result, ref.signals


@pytest.mark.parametrize("name", COMPOSED)
def test_default_step_within_0p1_percent_of_one_ode(fmu_dir, name):
    errs, _, _ = errors(name, {}, fmu_dir)
    assert max(errs.values()) <= 1e-3, errs


@pytest.mark.parametrize("name", COMPOSED)
def test_ten_times_the_step_within_1_percent_of_one_ode(fmu_dir, name):
    h = resolve_scenario(name).experiment.step_size
    errs, _, _ = errors(name, dict(step_size=10 * h, output_interval=10 * h), fmu_dir,
                        dict(output_interval=10 * h))
    assert max(errs.values()) <= 1e-2, errs


def _bounded(name, h, fmu_dir, stop_time=None):
    over = dict(step_size=h, output_interval=max(h, 1e-3))
    if stop_time:
        over["stop_time"] = stop_time
    errs, result, ref = errors(name, over, fmu_dir, dict(output_interval=max(h, 1e-3), **(
        {"stop_time": stop_time} if stop_time else {})))
    for col in resolve_scenario(name).experiment.headline:
        assert np.all(np.isfinite(result[col])), (h, col)
        bound = 2.0 * np.max(np.abs(ref[col])) + np.ptp(ref[col])
        assert np.max(np.abs(result[col])) <= bound, (h, col, errs)
    return errs


@pytest.mark.parametrize("name", COMPOSED)
def test_the_extreme_steps_do_not_diverge(fmu_dir, name):
    _bounded(name, 5e-3, fmu_dir)
    _bounded(name, 1e-5, fmu_dir, stop_time=0.05)


@pytest.mark.slow
@pytest.mark.parametrize("name", COMPOSED)
@pytest.mark.parametrize("h", [1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 2e-3, 5e-3])
def test_no_step_from_1e5_to_5e3_diverges(fmu_dir, name, h):
    _bounded(name, h, fmu_dir)
