"""Kim & Chang (1992): the controller FMU against the code, the paper's claims in co-simulation."""
from __future__ import annotations

import json

import numpy as np
import pytest

from components.kim_controller import StateFeedback, default_parameters
from scenarios.catalogue import resolve_scenario
from scenarios.run import simulate

from .fmus_test import _init, _slave


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_controller_fmu_matches_the_code(fmu_dir, mode):
    s, vr = _slave(fmu_dir, "StateFeedbackController")
    _init(s, vr, params={"mode": float(mode)})
    code = StateFeedback(default_parameters(mode=float(mode)))
    rng = np.random.default_rng(mode)
    for n in range(60):                       # communication step 1 ms, sample period 5 ms
        t = n * 1e-3
        inputs = {"r": 50.0, "y": float(40 * (1 - np.exp(-t / 0.05)) + rng.normal(0, 0.3)), "T_L": 2.0}
        s.setReal([vr["r"], vr["y"], vr["T_L"]], [inputs["r"], inputs["y"], inputs["T_L"]])
        s.doStep(t, 1e-3)
        expected = code.advance(t, 1e-3, inputs)
        assert s.getReal([vr["u"]])[0] == expected
    s.terminate()
    s.freeInstance()


def _run(fmu_dir, **over):
    r = simulate(resolve_scenario("velocity_step", {"stop_time": 1.0, **over}), fmu_dir)
    assert r.ok, r.error
    return r


def test_model2_follows_itae_at_150_rad_s(fmu_dir):
    """Stated tolerance: within 8 % of R of the ITAE prototype during the transient (the 5 ms hold of a
    50 rad/s design), 0.01 % at the end."""
    r = _run(fmu_dir, controller="feedback_linearization", reference=150.0)
    w, itae = r["motor.omega"], r["itae.omega"]
    assert np.max(np.abs(w - itae)) < 0.08 * 150
    assert abs(w[-1] - 150) < 0.015


def test_model2_rejects_the_load_without_integrator(fmu_dir):
    """The 10 N.m load applied at 0.5 s really hits the speed (a dip of several rad/s: with no load this
    fails), and Model #2 brings it back within 2 % of R in less than 0.35 s without an integrator
    (Kim & Chang Fig. 14), then holds it there to 0.1 %."""
    import numpy as np
    r = _run(fmu_dir, controller="feedback_linearization", reference=20.0, load_torque=10.0, load_on=0.5,
             load_off=5.0)
    t, w = r.time, r["motor.omega"]
    after = t >= 0.5
    assert 20.0 - w[after].min() > 5.0                            # the load acts
    outside = after & (np.abs(w - 20.0) > 0.02 * 20.0)
    recovered = t[outside].max() - 0.5
    assert 0.0 < recovered < 0.35
    assert abs(w[-1] - 20.0) < 0.02


def test_the_integrator_removes_the_steady_state_error(fmu_dir):
    plain = _run(fmu_dir, controller="taylor", reference=20.0, load_torque=5.0, load_on=0.5, load_off=5.0)
    integ = _run(fmu_dir, controller="taylor_integral", reference=20.0, load_torque=5.0, load_on=0.5,
                 load_off=5.0, stop_time=2.0)
    assert 20.0 - plain["motor.omega"][-1] > 2.0          # Model #1 alone: 3.2 rad/s short under 5 N.m
    assert abs(20.0 - integ["motor.omega"][-1]) < 0.02


def test_model1_error_grows_with_speed(fmu_dir):
    errors = [r - _run(fmu_dir, controller="taylor", reference=r, stop_time=0.8)["motor.omega"][-1]
              for r in (10.0, 50.0)]
    assert 0 < errors[0] < errors[1]


@pytest.mark.slow
def test_reproduce_kim1992(fmu_dir, tmp_path):
    from scenarios.papers.reproduce_kim import conclusions, reproduce

    metrics = reproduce(tmp_path, fmu_dir, show_progress=False)
    c = conclusions(metrics)
    assert c["a"]["holds"] and c["b"]["holds"] and c["c"]["holds"], c
    stored = json.loads((tmp_path / "metrics.json").read_text())
    for m in stored.values():
        assert {"rise_ms", "overshoot_pct", "ss_error_0p9s", "ss_error_end", "max_dev_from_itae", "load_dip",
                "recovery_s"} <= set(m)
    for fig in ("fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14"):
        assert (tmp_path / f"{fig}_kim1992.png").exists()
    assert "confirmed" in (tmp_path / "report.md").read_text()
