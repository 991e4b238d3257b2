"""Cho (2001): key numbers, the linear model against the co-simulation, the calibration."""
from __future__ import annotations

import numpy as np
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


# --- the reproduction: every number in metrics.json against the paper or an independent computation ------

#: tolerances against the thesis: its step numbers are read from its text (rounded to ms)
PAPER_TOL = {"rise": 0.03, "delay": 0.03, "breakaway": 0.01}


def _crossing(t, y, level):
    """First time ``y/y[-1]`` reaches ``level`` (linear interpolation): the test's own step timing."""
    r = y / y[-1]
    i = int(np.argmax(r >= level))
    return t[i - 1] + (level - r[i - 1]) / (r[i] - r[i - 1]) * (t[i] - t[i - 1])


def _rise_delay_ms(t, y):
    return 1e3 * (_crossing(t, y, 0.9) - _crossing(t, y, 0.1)), 1e3 * _crossing(t, y, 0.5)


def numerical_linearisation(overrides=None):
    """A, B and the force and position rows of the monolithic nonlinear equations, by central differences
    at the null (x_s = 0, p_A = p_B = P_s/2): independent of the code's transfer functions."""
    from scenarios.reference import ChoReference

    ref = ChoReference(resolve_scenario("force_step", overrides or {}))
    x0 = np.array(ref.x0(), float)
    scale = np.array([1e-7, 1e-5, 1e2, 1e2, 1e-8, 1e-6])
    n = x0.size
    a, c_f, c_y = np.zeros((n, n)), np.zeros(n), np.zeros(n)
    for j in range(n):
        d = np.zeros(n)
        d[j] = scale[j]
        a[:, j] = (np.array(ref.rhs(0, x0 + d, 0.0)) - np.array(ref.rhs(0, x0 - d, 0.0))) / (2 * scale[j])
        hi, lo = ref.values(0, x0 + d, 0.0), ref.values(0, x0 - d, 0.0)
        c_f[j] = (hi["cylinder.F"] - lo["cylinder.F"]) / (2 * scale[j])
        c_y[j] = (hi["cylinder.y"] - lo["cylinder.y"]) / (2 * scale[j])
    b = (np.array(ref.rhs(0, x0, 1e-3)) - np.array(ref.rhs(0, x0, -1e-3))) / 2e-3
    return a, b, c_f, c_y


def _freq(a, b, c, f_hz):
    s = 2j * np.pi * f_hz
    return complex(c @ np.linalg.solve(s * np.eye(a.shape[0]) - a, b))


@pytest.fixture(scope="module")
def cho(fmu_dir, tmp_path_factory):
    from scenarios.papers.reproduce_cho import reproduce

    out = tmp_path_factory.mktemp("cho")
    reproduce(out, fmu_dir, show_progress=False)
    import json
    return out, json.loads((out / "metrics.json").read_text())


@pytest.fixture(scope="module")
def open_loop_reference():
    from scenarios.reference import simulate_reference

    return simulate_reference(resolve_scenario("force_step", dict(stop_time=0.5, output_interval=1e-4))).signals


@pytest.mark.slow
def test_cho_step_numbers_against_the_thesis_and_the_monolithic_run(cho, open_loop_reference):
    _, m = cho
    ref = open_loop_reference
    assert m["force_step_rise_ms"] == pytest.approx(100.0, rel=PAPER_TOL["rise"])
    assert m["force_step_delay_ms"] == pytest.approx(39.0, rel=PAPER_TOL["delay"])
    assert m["position_step_rise_ms"] == pytest.approx(100.0, rel=PAPER_TOL["rise"])
    # the position delay is 29 ms in the thesis and cannot be reached with the force delay (the report says
    # why): checked against the monolithic run of the same equations instead
    for key, col in (("force", "cylinder.F"), ("position", "cylinder.y")):
        rise, delay = _rise_delay_ms(ref["time"], ref[col])
        assert m[f"{key}_step_rise_ms"] == pytest.approx(rise, rel=2e-3), key
        assert m[f"{key}_step_delay_ms"] == pytest.approx(delay, rel=2e-3), key


@pytest.mark.slow
def test_cho_experiment_set_reaches_the_experiment(cho):
    from scenarios.papers.calibrate_cho import UNKNOWNS

    ex = cho[1]["experiment_set"]
    assert ex["force_step_rise_ms"] == pytest.approx(84.0, rel=PAPER_TOL["rise"])
    assert ex["force_step_delay_ms"] == pytest.approx(40.0, rel=PAPER_TOL["delay"])
    assert ex["linear"]["breakaway_Kp"] == pytest.approx(2.7e-3, rel=PAPER_TOL["breakaway"])
    for name, (_, lo, hi) in UNKNOWNS.items():
        assert lo <= ex["values"][name] <= hi, name


@pytest.mark.slow
def test_cho_linear_numbers_against_the_linearised_equations(cho):
    """Poles, zeros, bandwidths and the breakaway gain from a numerical linearisation of the nonlinear
    equations (not from the code's transfer functions)."""
    _, m = cho
    a, b, c_f, c_y = numerical_linearisation()
    eig = np.linalg.eigvals(a)
    for re, im in m["open_loop_poles"]:                          # each pole of G_fu is a mode of the ODE
        assert np.min(np.abs(eig - complex(re, im))) < 1e-4 * abs(complex(re, im)), (re, im)
    # zeros of G_fu are the load poles: roots of m_p s^2 + b_p s + k_p from the parameter file
    from components.cylinder import default_parameters as cyl_defaults
    from components.loads import translational_defaults
    lp, cp = translational_defaults(), cyl_defaults()
    roots = np.roots([lp.mass + cp.piston_mass, cp.viscous_friction + lp.damping, lp.stiffness])
    for key in ("force_loop_zeros", "load_poles"):
        got = np.sort_complex(np.array([complex(*z) for z in m[key]]))
        assert np.allclose(got, np.sort_complex(roots), rtol=1e-9), key
    # open-loop -3 dB bandwidths of the linearised ODE, by bisection on its frequency response
    for key, c in (("force_bandwidth_hz", c_f), ("position_bandwidth_hz", c_y)):
        dc = abs(_freq(a, b, c, 0.0))
        lo, hi = 0.1, 1e3
        for _ in range(60):
            mid = (lo * hi) ** 0.5
            lo, hi = (mid, hi) if abs(_freq(a, b, c, mid)) > dc / 2 ** 0.5 else (lo, mid)
        assert m[key] == pytest.approx(lo, rel=1e-3), key
    # breakaway: the closed loop of the linearised ODE has only real slow poles just below it, not above
    kb = m["breakaway_Kp"]
    def slow_poles(k):
        ev = np.linalg.eigvals(a - k * np.outer(b, c_f))
        return ev[np.abs(ev) < 2e3]
    assert np.all(np.abs(slow_poles(0.98 * kb).imag) < 1e-6)
    assert np.any(np.abs(slow_poles(1.02 * kb).imag) > 1.0)
    ev_y = lambda k: np.linalg.eigvals(a - k * np.outer(b, c_y))
    kby = m["position_breakaway_Kp"]
    assert np.all(np.abs(ev_y(0.98 * kby)[np.abs(ev_y(0.98 * kby)) < 2e3].imag) < 1e-6)
    assert np.any(np.abs(ev_y(1.02 * kby)[np.abs(ev_y(1.02 * kby)) < 2e3].imag) > 1.0)


@pytest.mark.slow
def test_cho_frequency_response_points(cho):
    """Co-simulated small-signal points against the Bode diagram, and the linear values against the
    linearised equations."""
    _, m = cho
    a, b, c_f, c_y = numerical_linearisation()
    for c in m["frequency_response_check"]:
        assert abs(c["diff_db"]) < 1.0 and abs(c["diff_deg"]) < 5.0, c
        h = _freq(a, b, c_f if c["signal"] == "F" else c_y, c["frequency_hz"])
        assert c["lin_db"] == pytest.approx(20 * np.log10(abs(h)), abs=1e-3), c


@pytest.mark.slow
def test_cho_closed_loop_numbers_against_the_monolithic_loop(cho, open_loop_reference):
    """Each K_p of Fig. 3.9: steady-state error against 1/(1 + K_p G(0)) with G(0) from the monolithic open
    loop, overshoot against the monolithic closed loop, dampings against the linearised ODE's poles."""
    from scenarios.reference import simulate_reference

    _, m = cho
    g0 = open_loop_reference["cylinder.F"][-1] / 5.0
    a, b, c_f, _ = numerical_linearisation()
    for key, v in m["closed_loop"].items():
        kp = float(key)
        assert v["steady_state_error_linear"] == pytest.approx(1 / (1 + kp * g0), abs=1e-3), key
        ref = simulate_reference(resolve_scenario("force_p_control", dict(Kp=kp, reference=500.0))).signals
        f = ref["cylinder.F"]
        assert v["steady_state_error"] == pytest.approx((500.0 - f[-1]) / 500.0, abs=1e-3), key
        assert v["overshoot_pct"] == pytest.approx(100 * max(0.0, (f.max() - f[-1]) / f[-1]), abs=0.2), key
        assert v["stable"] and v["stable_linear"], key
        ev = np.linalg.eigvals(a - kp * np.outer(b, c_f))
        ev = ev[np.abs(ev + 3336.5) > 5]            # the mode G_fu cancels (p_A + p_B) is not in its loop
        dom = ev[np.argmin(np.abs(ev.real))]
        assert v["dominant_pole_damping"] == pytest.approx(-dom.real / abs(dom), abs=1e-3), key
        assert v["least_pole_damping"] == pytest.approx(min(-ev.real / np.abs(ev)), abs=1e-3), key
    assert m["closed_loop"]["0.0117"]["dominant_pole_damping"] == pytest.approx(0.61, abs=0.01)


@pytest.mark.slow
def test_cho_highest_p_bandwidths_are_the_boundary_of_the_overshoot_limit(cho):
    """At the reported gain the step (scipy, from the linearised ODE) overshoots at most the limit; one grid
    step (x 1.122) higher it overshoots more or the bandwidth drops. The bandwidth is that of the closed loop."""
    from scipy.signal import StateSpace, step

    _, m = cho
    a, b, c_f, c_y = numerical_linearisation()
    t = np.linspace(0, 0.5, 5001)

    def loop(k, c):
        acl = a - k * np.outer(b, c)
        _, y = step(StateSpace(acl, k * b[:, None], c[None, :], [[0.0]]), T=t)
        dc = _freq(acl, k * b, c, 0.0).real
        lo, hi = 0.1, 1e3
        for _ in range(60):
            mid = (lo * hi) ** 0.5
            lo, hi = (mid, hi) if abs(_freq(acl, k * b, c, mid)) > abs(dc) / 2 ** 0.5 else (lo, mid)
        return 100 * (y.max() - dc) / dc, lo

    for limit, v in m["p_control_max_bandwidth_hz"].items():
        for name, c in (("force", c_f), ("position", c_y)):
            k = v[f"{name}_Kp"]
            over, bw = loop(k, c)
            assert over <= float(limit) + 0.05 and v[name] == pytest.approx(bw, rel=5e-3), (limit, name)
            over_up, bw_up = loop(k * 10 ** (14 / 280), c)
            assert over_up > float(limit) or bw_up < bw, (limit, name)
        assert v["force_steady_state_error"] == pytest.approx(
            1 / (1 + v["force_Kp"] * _freq(a, b, c_f, 0.0).real), abs=1e-3)


@pytest.mark.slow
def test_cho_pid_pole_placement_counts(cho):
    """Which coefficients of s D(s) + N(s)(K_d s^2 + K_p s + K_i) three gains reach. From the linearised ODE:
    deg N = deg D - r, with the relative degree r the first nonzero Markov parameter c A^(r-1) b (the
    finite-difference Jacobian keeps the structural zeros exact); N s^2, N s and N reach deg N + 3
    coefficients, three independent columns."""
    _, m = cho
    a, b, c_f, c_y = numerical_linearisation()
    n_poles = len(m["open_loop_poles"])                    # checked above as modes of the ODE
    for name, c in (("force", c_f), ("position", c_y)):
        markov = [abs(c @ np.linalg.matrix_power(a, k) @ b) for k in range(a.shape[0])]
        r = 1 + next(k for k, v in enumerate(markov) if v > 0)
        got = m["pid_pole_placement"][name]
        assert got["degree"] == n_poles + 1, name
        assert got["coefficients_depending_on_gains"] == (n_poles - r) + 3, name
        assert got["rank"] == 3, name
    assert m["pid_pole_placement"]["force"]["coefficients_depending_on_gains"] == 5    # thesis: 3 gains, 5 coefs


@pytest.mark.slow
def test_cho_parameters_and_figures(cho):
    from scenarios.papers.reproduce_cho import linear_model

    out, m = cho
    p = linear_model()
    assert m["parameters"] == {k: getattr(p, k) for k in p.__dataclass_fields__}
    assert m["parameters"]["ap"] == pytest.approx(1.65e-3)                    # Table 3.2
    for fig in ("fig3_2", "fig3_3", "fig3_5", "fig3_6", "fig3_8", "fig3_9", "fig4_1", "fig4_2", "fig4_4"):
        assert (out / f"{fig}_cho2001.png").stat().st_size > 10_000, fig
    report = (out / "report.md").read_text()
    assert f"{m['experiment_set']['force_step_rise_ms']:.1f} ms" in report
    assert "least damping of any pole" in report and "dominant pole damping" in report
