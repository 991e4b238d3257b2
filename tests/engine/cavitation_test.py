"""The cavitation scenario with the FMUs: the floor holds, the cavity volume balances, and without the floor the
same run falls below vacuum."""
from __future__ import annotations

import numpy as np
import pytest

from components.cylinder import default_parameters as cylinder_defaults
from scenarios.catalogue import resolve_scenario, scenario_names
from scenarios.run import simulate

NAME = "cavitation_overrunning_load"
RECORD = "cylinder.Q_A,cylinder.v,cylinder.V_cav_A"


def _run(fmu_dir, **over):
    r = simulate(resolve_scenario(NAME, dict(over, outputs=RECORD)), fmu_dir)
    assert r.ok, r.error
    return r


def test_a_cavitation_scenario_ships():
    assert any("cavitation" in n for n in scenario_names())


def test_chamber_stays_at_or_above_vapour_pressure(fmu_dir):
    p_vap = cylinder_defaults().vapour_pressure
    r = _run(fmu_dir)
    assert r["cylinder.p_A"].min() >= p_vap
    assert r["cylinder.p_A"].min() < p_vap + 1.0                 # it does reach the floor
    assert r["cylinder.V_cav_A"].max() > 1e-6                     # a real cavity (cm^3)


def test_cavity_volume_is_the_unfilled_swept_volume(fmu_dir):
    """While chamber A sits at the floor, its cavity grows by what the piston sweeps minus what the valve
    delivers: V_cav(t1) - V_cav(t0) = int (A_A v - Q_A) dt (2 %; the flow is recorded at the step start)."""
    r = _run(fmu_dir, output_interval=1e-4)
    t, cav = r.time, r["cylinder.V_cav_A"]
    area = cylinder_defaults().area_a
    on = np.nonzero(cav > 0)[0]
    i0, i1 = on[0] + 20, on[-1]                                   # well inside the cavitating interval
    swept = np.trapezoid(area * r["cylinder.v"][i0:i1 + 1] - r["cylinder.Q_A"][i0:i1 + 1], t[i0:i1 + 1])
    assert cav[i1] - cav[i0] == pytest.approx(swept, rel=0.02)


def test_without_the_floor_the_same_run_falls_below_vacuum(fmu_dir):
    r = _run(fmu_dir, cavitation=0.0)
    assert r["cylinder.p_A"].min() < -101325.0
    assert r["cylinder.V_cav_A"].max() == 0.0
