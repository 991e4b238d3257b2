"""Kim & Chang (1992): the controller FMU against the code, the paper's claims in co-simulation."""
from __future__ import annotations

import json

import numpy as np
import pytest

from components.kim_controller import StateFeedback, default_parameters
from scenarios.catalogue import resolve_scenario
from scenarios.run import simulate

from ..fmu.fmus_test import _init, _slave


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


# --- the reproduction: every number in metrics.json against a monolithic run with the test's own measures ----

def _itae(t, r, omega=50.0):
    """ITAE prototype step response (eq. 37), from scipy: independent of the controller code."""
    from scipy.signal import lti, step

    _, y = step(lti([omega ** 3], [1.0, 1.75 * omega, 2.15 * omega ** 2, omega ** 3]), T=t)
    return r * y


def _measures(t, w, u, p_l, run, ideal):
    """The test's own versions of the reproduction's measures (see ``reproduce_kim.step_metrics``)."""
    r = run.reference
    i90 = min(np.searchsorted(t, 0.9), len(t) - 1)
    first = lambda lv: t[np.argmax(w >= lv)]
    out = dict(rise_ms=1e3 * (first(0.9 * r) - first(0.1 * r)) if np.any(w >= 0.9 * r) else None,
               ideal_rise_ms=1e3 * (t[np.argmax(ideal >= 0.9 * r)] - t[np.argmax(ideal >= 0.1 * r)]),
               min_speed=w.min(), ss_error_0p9s=r - w[i90], ss_error_end=r - w[-1],
               max_dev_from_itae=np.max(np.abs(w - _itae(t, r))[:i90]),
               max_dev_from_ideal=np.max(np.abs(w - ideal)[:i90]),
               max_command_V=np.max(np.abs(u)), max_load_pressure_bar=np.max(p_l) / 1e5)
    before = t < run.load_on if run.load_torque and run.load_on > 0 else np.ones_like(t, bool)
    out["overshoot_pct"] = 100 * max(0.0, (w[before].max() - r) / r)
    if run.load_torque and 0 < run.load_on < t[-1]:
        end = min(run.load_off, t[-1])
        win = (t >= run.load_on) & (t < end)
        out["load_dip"] = r - w[(t >= run.load_on) & (t <= end)].min()
        outside = win & (np.abs(w - r) > 0.02 * r)
        last = t[outside].max() if outside.any() else run.load_on
        out["recovery_s"] = None if last >= t[win][-1] else (t[t > last][0] - run.load_on if outside.any() else 0.0)
        out["error_while_loaded"] = np.mean(r - w[win & (t >= end - 0.1)])
    elif run.load_torque:
        out.update(load_dip=None, recovery_s=None, error_while_loaded=np.mean(r - w[t >= t[-1] - 0.1]))
    else:
        out.update(load_dip=None, recovery_s=None, error_while_loaded=None)
    return out


#: tolerances of the co-simulated measures against the monolithic run: the output grid is 1 ms, so rise and
#: recovery times are good to one or two rows; speeds to 0.3 % of R plus 0.02 rad/s
TOL = dict(ms=1.5, s=2.5e-3, speed_rel=3e-3, speed_abs=0.02, rel=0.01)


@pytest.fixture(scope="module")
def kim(fmu_dir, tmp_path_factory):
    from scenarios.papers.reproduce_kim import reproduce

    out = tmp_path_factory.mktemp("kim")
    reproduce(out, fmu_dir, show_progress=False)
    return out, json.loads((out / "metrics.json").read_text())


@pytest.mark.slow
def test_kim_every_metric_against_the_monolithic_run(kim):
    import csv

    from scenarios.papers.reproduce_kim import runs
    from scenarios.reference import simulate_reference

    out, metrics = kim
    assert set(metrics) == {r.key for r in runs()}
    for run in runs():
        got = metrics[run.key]
        ref = simulate_reference(resolve_scenario("velocity_step", run.overrides())).signals
        with open(out / "csv" / f"{run.key}.csv") as fh:
            rows = list(csv.DictReader(fh))
        ideal = np.array([float(row["ideal.omega"]) for row in rows])
        want = _measures(ref["time"], ref["motor.omega"], ref["controller.u"], ref["motor.p_L"], run, ideal)
        r = run.reference
        for key, value in want.items():
            if value is None:
                assert got[key] is None, (run.key, key)
                continue
            if key in ("rise_ms", "ideal_rise_ms"):
                tol = TOL["ms"]
            elif key == "recovery_s":
                tol = TOL["s"]
            elif key in ("max_command_V", "max_load_pressure_bar"):
                tol = TOL["rel"] * abs(value)
            elif key == "overshoot_pct":
                tol = 100 * (TOL["speed_rel"] + TOL["speed_abs"] / r)
            else:
                tol = TOL["speed_rel"] * r + TOL["speed_abs"]
            assert got[key] == pytest.approx(value, abs=tol), (run.key, key, got[key], value)
        assert got["max_dev_from_itae_pct"] == pytest.approx(100 * got["max_dev_from_itae"] / r)


@pytest.mark.slow
def test_kim_paper_claims_with_the_tests_thresholds(kim):
    """The paper's conclusions, judged here with thresholds of this test (not the report's)."""
    _, m = kim
    # (a) Model #1: error grows with R and with the load (error while the load is on, not the dip)
    err = [m[f"fig07_taylor_R{r}"]["ss_error_end"] for r in (10, 30, 50)] + [m["extra_taylor_R150"]["ss_error_end"]]
    assert all(np.diff(err) > 0) and err[0] > 0, err
    loaded = [m[f"fig08_taylor_R20_TL{tl}"]["error_while_loaded"] for tl in (5, 10)]
    assert 2.0 < loaded[0] < loaded[1], loaded                 # several rad/s, more under 10 N.m
    # (b) the integrator removes it; its transient is worse at 150 rad/s than at 10, and worse still loaded
    for key in ("fig09_taylor_integral_R10", "fig09_taylor_integral_R50", "fig13_taylor_integral_R150_TL0",
                "fig13_taylor_integral_R150_TL5"):
        assert abs(m[key]["ss_error_end"]) < 0.01 * m[key]["reference"], key
    assert m["fig13_taylor_integral_R150_TL0"]["max_dev_from_ideal_pct"] > \
        1.5 * m["fig09_taylor_integral_R10"]["max_dev_from_ideal_pct"]
    assert m["fig13_taylor_integral_R150_TL5"]["rise_ms"] > m["fig13_taylor_integral_R150_TL0"]["rise_ms"] + 10
    # (c) Model #2 follows ITAE at every operating point (also loaded from t = 0), rejects the load
    dev = [m[f"fig11_feedback_linearization_R{r}"]["max_dev_from_itae_pct"] for r in (10, 30, 50)] + \
        [m[f"fig13_feedback_linearization_R150_TL{tl}"]["max_dev_from_itae_pct"] for tl in (0, 5)]
    assert max(dev) < 10.0 and max(dev) / min(dev) < 1.3, dev
    for key in ("fig12_feedback_linearization_R20_TL5", "fig12_feedback_linearization_R20_TL10",
                "fig14_feedback_linearization_R150_TL5", "fig14_feedback_linearization_R150_TL10"):
        assert m[key]["load_dip"] > 0.1 * m[key]["reference"], key           # the load acts
        assert m[key]["recovery_s"] is not None and m[key]["recovery_s"] < 0.5, key
        assert abs(m[key]["error_while_loaded"]) < 0.005 * m[key]["reference"], key
    # the loaded start: equilibrium by default, and the zero state turns the motor backwards
    assert m["fig13_feedback_linearization_R150_TL5"]["loaded_start"] == "equilibrium"
    assert m["fig13_feedback_linearization_R150_TL5"]["min_speed"] > -0.1
    assert m["extra_zero_start_feedback_linearization_R150_TL5"]["min_speed"] < -5.0


@pytest.mark.slow
def test_kim_figures_and_report(kim):
    out, m = kim
    for fig in ("fig07", "fig08", "fig09", "fig10", "fig11", "fig12", "fig13", "fig14"):
        assert (out / f"{fig}_kim1992.png").stat().st_size > 10_000, fig
    report = (out / "report.md").read_text()
    for key in ("fig08_taylor_R20_TL5", "fig08_taylor_R20_TL10"):
        assert f"{m[key]['error_while_loaded']:.3g}" in report, key          # (a) quotes the loaded error
    assert "Criterion" in report and "equilibrium start" in report


def test_loaded_equilibrium_holds_the_motor(fmu_dir):
    """Started from ``loaded_equilibrium`` with the valve command held at its spool, the motor stays at rest
    under the load; from the zero state it turns backwards."""
    from scenarios.papers.reproduce_kim import loaded_equilibrium
    from components.gear_motor import GearMotor, default_parameters as motor_defaults
    from components.interfaces import FlowPort, RotationalLoadPort
    from components.servovalve import Servovalve, default_parameters as valve_defaults

    eq = loaded_equilibrium(5.0)
    pa, pb = eq["motor.initial_pressure_a"], eq["motor.initial_pressure_b"]
    assert pa - pb == pytest.approx(5.0 / 1.958e-6)      # D_m P_L = T_L
    assert pa + pb == pytest.approx(7e6)                 # on the symmetric case p_A + p_B = P_s + P_T
    motor = GearMotor(motor_defaults(initial_pressure_a=pa, initial_pressure_b=pb))
    valve = Servovalve(valve_defaults())
    x, xv = motor.initial_state(), eq["servovalve.initial_spool"]
    for _ in range(100):
        qa, qb = valve.ports(xv, xv / valve.kvc, x[1], x[2])      # the command that holds the spool
        x = motor.step(x, 1e-3, qa, qb, RotationalLoadPort(5.0))
    assert abs(x[0]) < 1e-3 and x[1] - x[2] == pytest.approx(pa - pb, rel=1e-4)
    zero = GearMotor(motor_defaults())
    y = zero.initial_state()
    for _ in range(20):
        y = zero.step(y, 1e-3, FlowPort(0.0, 0.0, y[1]), FlowPort(0.0, 0.0, y[2]), RotationalLoadPort(5.0))
    assert y[0] < -1.0
