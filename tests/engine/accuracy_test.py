"""Co-simulation against the monolithic Radau reference of the same physics core.

Default tier: one scenario of each system, at the default step and ten times larger, plus a
dense step-size sweep of the stiff force system (densely around pi/omega_h = 2.17e-4 s, where
a plain cut has an unstable band).  Slow tier (-m slow): every scenario.
"""
from __future__ import annotations

import numpy as np
import pytest

from scenarios.catalogue import resolve_scenario, scenario_names
from scenarios.reference import simulate_reference
from scenarios.run import simulate

#: accuracy targets: max error / range of each headline signal, against the monolithic Radau run (stricter
#: than against the same co-simulation at 1e-5 s): 0.1 % at the papers' steps and at ten times them
TOL_DEFAULT, TOL_TEN_TIMES = 1e-3, 1e-3
#: scenarios allowed more than 0.1 % at ten times their step: none (cavitation_overrunning_load needed 2e-3
#: while its 20 kN arrived as a step; built up over 2 ms, with the load's force rate dF_dt, it is 5.8e-4)
#: position_servo (built from ports) is held to issue 21's 1 % at ten times its step (measured 7.0e-3 in
#: cylinder.p_A: at 1 ms the plant step equals the PID's sample period and the 10 mm step's pressure surge
#: lasts some 3 ms; tests/engine/composed_test.py)
TEN_TIMES_EXCEPTIONS: dict[str, float] = {"position_servo": 1e-2}


def max_rel_errors(name, overrides, fmu_dir, ref_overrides=None):
    rs = resolve_scenario(name, overrides)
    result = simulate(rs, fmu_dir)
    assert result.ok, result.error
    ref = simulate_reference(resolve_scenario(name, ref_overrides or overrides)).signals
    out = {}
    for col in rs.experiment.headline:
        b = np.interp(result.time, ref["time"], ref[col])
        rng = np.ptp(ref[col])
        out[col] = float(np.max(np.abs(result[col] - b)) / rng) if rng > 0 else 0.0
    return out


FAST = [
    ("force_step", dict(stop_time=0.15)),
    ("velocity_step", dict(stop_time=0.6, controller="feedback_linearization", reference=150)),
]
#: ten times the step, every case the target names: both Cho loops at the thesis gains, all three Kim
#: controllers with and without the 10 N.m load pulse (R = 20 rad/s, load from 1 s to 1.5 s)
TEN_TIMES = [("force_step", dict(stop_time=0.3)), ("force_sine", dict(stop_time=1.0))] + [
    ("force_p_control", dict(Kp=kp, stop_time=0.3)) for kp in (1.7e-3, 2.7e-3, 11.7e-3)] + [
    ("velocity_step", dict(controller=c, **load)) for c in ("feedback_linearization", "taylor", "taylor_integral")
    for load in ({}, dict(reference=20.0, load_torque=10.0))]


@pytest.mark.parametrize("name, base", FAST)
def test_default_step_within_0p1_percent(fmu_dir, name, base):
    errs = max_rel_errors(name, base, fmu_dir)
    assert max(errs.values()) <= TOL_DEFAULT, errs


@pytest.mark.parametrize("name, base", TEN_TIMES)
def test_ten_times_larger_step_within_0p1_percent(fmu_dir, name, base):
    h = resolve_scenario(name, base).experiment.step_size
    over = dict(base, step_size=10 * h, output_interval=10 * h)
    errs = max_rel_errors(name, over, fmu_dir, ref_overrides=dict(base, output_interval=10 * h))
    assert max(errs.values()) <= TOL_TEN_TIMES, errs


SWEEP = [1e-5, 3e-5, 6e-5, 1e-4, 1.5e-4, 1.8e-4, 1.88e-4, 1.95e-4, 2.0e-4, 2.05e-4, 2.1e-4, 2.16e-4, 2.2e-4,
         2.5e-4, 3.3e-4, 5e-4, 7e-4, 1e-3]


def test_no_step_size_diverges_force_system(fmu_dir):
    base = dict(stop_time=0.05, output_interval=1e-3)
    ref = simulate_reference(resolve_scenario("force_step", base)).signals
    errors = []
    for h in SWEEP:
        r = simulate(resolve_scenario("force_step", dict(base, step_size=h)), fmu_dir)
        assert r.ok, r.error
        f = r["cylinder.F"]
        b = np.interp(r.time, ref["time"], ref["cylinder.F"])
        err = np.max(np.abs(f - b)) / np.ptp(ref["cylinder.F"])
        errors.append(err)
        assert np.all(np.isfinite(f)) and err < 0.01 * max(1.0, h / 1e-4), (h, err)
    err = dict(zip(SWEEP, errors))
    # converges, and no band of anomalous error near pi/omega_h = 2.17e-4 s
    assert err[1e-5] < err[1e-4] < err[1e-3], err
    band = [e for h, e in err.items() if 1.88e-4 <= h <= 2.2e-4]
    assert max(band) <= 2.0 * max(err[1.5e-4], err[3.3e-4]), err
    assert max(e for h, e in err.items() if h <= 3.3e-4) < 1e-3, err


def test_plain_zoh_cut_is_what_the_jacobian_coupling_fixes(fmu_dir):
    """The same cut without interface Jacobians, stepped as a Jacobi master does, blows up at the thesis-like
    1e-4 s step; with the Jacobians it follows the monolithic run under either order."""
    zoh = simulate(resolve_scenario("force_step", dict(stop_time=0.05, coupling="zoh", order="jacobi")), fmu_dir)
    # it oscillates between the vapour floor and far above the supply (the floor keeps it bounded)
    assert (not zoh.ok) or np.ptp(zoh["cylinder.F"][-50:]) > 3800
    for order in ("jacobi", "experiment"):
        errs = max_rel_errors("force_step", dict(stop_time=0.05, order=order, output_interval=1e-3), fmu_dir)
        assert max(errs.values()) < 1e-3, (order, errs)


def test_valve_first_removes_the_exchange_delay(fmu_dir):
    """Valve before cylinder, with the flow's time reference t_Q: the cylinder gets the valve's response to the
    same step's command. At a 1 ms exchange the force step is then 10 times closer to the monolithic run than
    one Jacobi group, which has the one-step delay (measured 8.0e-5 against 2.0e-3)."""
    base = dict(stop_time=0.2, step_size=1e-3, output_interval=1e-3)
    gs = max(max_rel_errors("force_step", base, fmu_dir).values())
    jacobi = max(max_rel_errors("force_step", dict(base, order="jacobi"), fmu_dir).values())
    assert gs < 2e-4 and jacobi > 10 * gs, (gs, jacobi)


def test_no_step_size_diverges_velocity_system(fmu_dir):
    """Exchange steps from 1e-5 to 1e-3 s: the whole speed transient within 1e-4 of its range of the
    monolithic run (measured 1.4e-5 at 1e-3 s), and the error falls with the step (second order: 100 times
    from 1e-3 to 1e-4 s)."""
    base = dict(stop_time=0.3, controller="feedback_linearization", reference=50, output_interval=1e-3)
    ref = simulate_reference(resolve_scenario("velocity_step", base)).signals
    errors = {}
    for h in (1e-5, 1e-4, 2.5e-4, 1e-3):
        r = simulate(resolve_scenario("velocity_step", dict(base, step_size=h)), fmu_dir)
        assert r.ok, (h, r.error)
        b = np.interp(r.time, ref["time"], ref["motor.omega"])
        errors[h] = float(np.max(np.abs(r["motor.omega"] - b)) / np.ptp(ref["motor.omega"]))
    assert max(errors.values()) < 1e-4, errors
    assert errors[1e-3] > 30 * errors[1e-4] > 30 * errors[1e-5], errors


ALL = [n for n in scenario_names()]


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL)
def test_every_scenario_default_step(fmu_dir, name):
    errs = max_rel_errors(name, {}, fmu_dir)
    assert max(errs.values()) <= TOL_DEFAULT, errs


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL)
def test_every_scenario_ten_times_step_0p1_percent(fmu_dir, name):
    h = resolve_scenario(name, {}).experiment.step_size
    over = dict(step_size=10 * h, output_interval=10 * h)
    errs = max_rel_errors(name, over, fmu_dir, ref_overrides=dict(output_interval=10 * h))
    assert max(errs.values()) <= TEN_TIMES_EXCEPTIONS.get(name, TOL_TEN_TIMES), errs


def test_force_system_follows_the_transient_at_large_steps(fmu_dir):
    """The FMUs integrate their stiff states themselves, so exchange steps of 2 and 5 ms (20 and 50 times the
    paper's) stay stable and follow the whole transient: measured 3.2e-4 and 1.9e-3 of the range, bounded
    here by 1e-3 and 4e-3, and the error is second order in the step (ratio 6.25 for 2 -> 5 ms)."""
    errors = {}
    for h in (2e-3, 5e-3):
        r = simulate(resolve_scenario("force_step", dict(stop_time=0.4, step_size=h)), fmu_dir)
        assert r.ok, (h, r.error)
        ref = simulate_reference(resolve_scenario("force_step", dict(stop_time=0.4, output_interval=h))).signals
        errors[h] = max(float(np.max(np.abs(r[c] - ref[c])) / np.ptp(ref[c])) for c in ("cylinder.F", "cylinder.y"))
    assert errors[2e-3] < 1e-3 and errors[5e-3] < 4e-3, errors
    assert 4.0 < errors[5e-3] / errors[2e-3] < 9.0, errors


#: one Jacobi group (how libcosim, FMPy's SSP runner and FMPy's container step the FMUs), against the same
#: monolithic run: max error / range of the headline signals per scenario (docs/jacobi-hosts.md has the
#: measured figures and where the rest of the error comes from). cavitation_overrunning_load had 2.7e-2 while
#: the load's force reached the cylinder one step late under Jacobi (now the load evaluates it at the end of its
#: step with its time t_F, as a valve does its flow with t_Q); velocity_step keeps a one-plant-step delay
#: between controller and servovalve (4.8e-3, within the 1e-2 promised)
JACOBI_BOUNDS = {
    "cavitation_overrunning_load": 2e-3,
    "force_p_control": 2e-3,
    "force_sine": 1e-4,
    "force_step": 1e-3,
    "position_pid": 1e-3,
    "position_sine": 1e-4,
    "position_step": 1e-3,
    "velocity_open_loop": 1e-4,
    "velocity_step": 7e-3,
    # built from ports (measured 4.3e-3, 2.0e-3, 6.2e-6): in the closed loops the controller's command
    # reaches the valve one plant step late, as in velocity_step; ppcv_motor_open_loop in libcosim 2.4e-4
    # (tests/fmu/interop_test.py: libcosim's run differs from our Jacobi run there)
    "position_servo": 5e-3,
    "ppcv_motor": 3e-3,
    "ppcv_motor_open_loop": 5e-4,
}
#: the default tier: the scenario that was off and the one with the largest figure (shortened); every
#: scenario at full length in the slow tier (libcosim too: tests/fmu/interop_test.py)
JACOBI_FAST = [("cavitation_overrunning_load", {}), ("velocity_step", dict(stop_time=0.3))]


def test_every_scenario_has_a_jacobi_bound():
    assert set(JACOBI_BOUNDS) == set(ALL)


@pytest.mark.parametrize("name, over", JACOBI_FAST, ids=[n for n, _ in JACOBI_FAST])
def test_one_jacobi_group_within_its_bound(fmu_dir, name, over):
    errs = max_rel_errors(name, dict(over, order="jacobi"), fmu_dir, ref_overrides=over)
    assert max(errs.values()) <= JACOBI_BOUNDS[name], errs


@pytest.mark.slow
@pytest.mark.parametrize("name", ALL)
def test_every_scenario_in_one_jacobi_group_within_its_bound(fmu_dir, name):
    errs = max_rel_errors(name, dict(order="jacobi"), fmu_dir, ref_overrides={})
    assert max(errs.values()) <= JACOBI_BOUNDS[name], errs


#: velocity_step co-simulation (FMUs, Model #2 at 150 rad/s, 0.6 s) against Kim & Chang's one-state load-port ODE
#: written out in the test helper (tests/physics/kim_load_flow.py) with the same sampled controller: max error /
#: range of x_v, omega and P_L (measured 3.6e-8, 1.4e-7, 3.0e-7: the two-chamber cut adds nothing measurable)
LOAD_PORT_BOUND = 2e-6


def test_velocity_step_follows_the_papers_load_port_ode(fmu_dir):
    from components.kim_controller import StateFeedback, default_parameters as controller_defaults
    from tests.physics.kim_load_flow import LoadFlowModel

    over = dict(stop_time=0.6, controller="feedback_linearization", reference=150)
    result = simulate(resolve_scenario("velocity_step", over), fmu_dir)
    assert result.ok, result.error
    model, controller = LoadFlowModel(), StateFeedback(controller_defaults(mode=0))
    ts, x, rows = controller.clock.ts, model.x0(), []
    for k in range(int(round(0.6 / ts))):
        u = controller.sample({"r": 150.0, "y": x[1], "T_L": 0.0})
        seg = model.simulate(np.linspace(k * ts, (k + 1) * ts, 6), lambda t: u, lambda t: 0.0, x0=x)
        rows.append(seg[:, :-1])
        x = list(seg[:, -1])
    ode = np.concatenate(rows + [np.array(x)[:, None]], axis=1)
    t_ode = np.linspace(0.0, 0.6, ode.shape[1])
    errs = {}
    for col, i in (("servovalve.x_v", 0), ("motor.omega", 1), ("motor.p_L", 2)):
        ref = np.interp(result.time, t_ode, ode[i])
        errs[col] = float(np.max(np.abs(result[col] - ref)) / np.ptp(ode[i]))
    assert max(errs.values()) <= LOAD_PORT_BOUND, errs
