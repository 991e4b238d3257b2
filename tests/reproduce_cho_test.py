"""Cho (2001): key numbers, the linear model against the co-simulation, the calibration."""
from __future__ import annotations

import pytest

from components.cylinder import default_parameters as cylinder_defaults
from components.pressure_valve import default_parameters as valve_defaults
from scenarios.papers.calibrate_cho import UNKNOWNS, calibrate, linear_metrics
from scenarios.catalogue import resolve_scenario
from scenarios.papers.reproduce_cho import compare_bode, linear_model, simulated_frequency_response
from scenarios.run import simulate
from components.cho_linear import step_timing


def test_calibration_reproduces_its_stored_result():
    cal = calibrate("simulated")
    stored = {**dict(valve_defaults()), **dict(cylinder_defaults())}
    for name in UNKNOWNS:
        assert cal.values[name] == pytest.approx(stored[name], rel=2e-3), name


def test_calibrated_defaults_reach_the_thesis_numbers():
    m = linear_metrics({})
    assert m["force_step_rise_ms"] == pytest.approx(100, rel=0.01)
    assert m["force_step_delay_ms"] == pytest.approx(39, rel=0.02)
    assert m["breakaway_Kp"] == pytest.approx(2.7e-3, rel=0.01)


def test_experiment_set_is_reachable():
    cal = calibrate("experiment")
    assert all(abs(v) < 3.0 for v in cal.residuals_pct().values()), cal.residuals_pct()
    for name, (_, lo, hi) in UNKNOWNS.items():
        assert lo <= cal.values[name] <= hi


def test_cosim_step_timing(fmu_dir):
    r = simulate(resolve_scenario("force_step", dict(stop_time=0.5)), fmu_dir)
    rise, delay = step_timing(r.time, r["cylinder.F"])
    assert 1e3 * rise == pytest.approx(100, rel=0.03)      # nonlinear 5 V step vs the linear fit: +1 %
    assert 1e3 * delay == pytest.approx(39, rel=0.03)


def test_linear_model_matches_cosimulation_frequency_response(fmu_dir):
    """Five frequencies, small signal: within 1 dB and 5 degrees of the Bode diagram."""
    rows = simulated_frequency_response((2.0, 5.0, 10.0, 20.0, 40.0), fmu_dir, settle=0.25, periods=2)
    for c in compare_bode(rows, linear_model()):
        assert abs(c["diff_db"]) < 1.0 and abs(c["diff_deg"]) < 5.0, c


@pytest.mark.slow
def test_reproduce_cho2001(fmu_dir, tmp_path):
    import json

    from scenarios.papers.reproduce_cho import reproduce

    reproduce(tmp_path, fmu_dir, show_progress=False)
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("force_step_rise_ms", "force_step_delay_ms", "position_step_rise_ms", "position_step_delay_ms",
                "breakaway_Kp", "force_bandwidth_hz", "position_bandwidth_hz", "force_loop_zeros", "load_poles",
                "closed_loop"):
        assert key in m
    for v in m["closed_loop"].values():
        assert {"steady_state_error", "overshoot_pct", "stable"} <= set(v)
    for fig in ("fig3_2", "fig3_3", "fig3_5", "fig3_6", "fig3_8", "fig3_9", "fig4_1", "fig4_2", "fig4_4"):
        assert (tmp_path / f"{fig}_cho2001.png").exists()
