"""The one-ODE model of any circuit (scenarios/one_ode.py) against the papers' hand-coupled references
(ChoReference, KimReference in scenarios/reference.py, written out for those two circuits), on every
scenario, on circuits the papers do not have, and against the co-simulation of a circuit wired by name.

Fast tier: every scenario (the closed Cho loops over their first 0.1 s), and the new circuits.  Slow tier
(-m slow): every scenario over its whole run.
"""
from __future__ import annotations

import copy

import numpy as np
import pytest

from scenarios.catalogue import load_scenario, resolve_scenario, scenario_names
from scenarios.model import ComponentSpec, Connection, ScenarioError, Signal
from scenarios.one_ode import OneODE, adapter_class
from scenarios.reference import hand_coupled_fixed_step, hand_coupled_model, simulate_fixed_step, simulate_reference

#: equality with the hand-coupled references: max difference / range of every recorded signal
TOL = 1e-9
#: the closed Cho loops sample 1,000 times a second (a segment each): over 0.1 s in the fast tier
SHORT = {"force_p_control": dict(stop_time=0.1), "position_pid": dict(stop_time=0.1)}


def max_difference(a: np.ndarray, b: np.ndarray, columns) -> dict[str, float]:
    assert np.array_equal(a["time"], b["time"])
    out = {}
    for c in columns:
        rng = float(np.ptp(a[c])) or 1.0
        out[c] = float(np.max(np.abs(a[c] - b[c]))) / rng
    return out


def _compare(name, overrides, tol=TOL):
    old = hand_coupled_model(resolve_scenario(name, overrides)).simulate()
    new = simulate_reference(resolve_scenario(name, overrides))
    cols = resolve_scenario(name, overrides).experiment.outputs
    assert list(new.signals.dtype.names) == ["time"] + cols
    diff = max_difference(old.signals, new.signals, cols)
    assert max(diff.values()) <= tol, diff
    return old, new


#: the scenarios of the papers' two circuits (the composed ones have no hand-coupled form)
PAPER_SCENARIOS = [n for n in scenario_names() if load_scenario(n).reference]


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_equals_the_hand_coupled_reference(name):
    _compare(name, SHORT.get(name, {}))


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SHORT))
def test_equals_the_hand_coupled_reference_over_the_whole_run(name):
    _compare(name, {})


def test_equals_with_the_load_pulse():
    _compare("velocity_step", dict(controller="taylor_integral", reference=20.0, load_torque=10.0, load_on=0.2,
                                   load_off=0.35, stop_time=0.5))


#: the load pulse of Kim & Chang sec. 5.4 switches at 1.0 and 1.5 s, on sample instants of the 5 ms controller:
#: there the two forms put switch and sample on either side of each other by rounding (the same as in
#: test_kim_motor_under_a_pid_equals_the_hand_coupled_form); measured 5.9e-9 of range (taylor), below 1e-9 for
#: the other two controllers
TOL_SWITCH_ON_SAMPLE = 1e-8


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["feedback_linearization", "taylor", "taylor_integral"])
def test_equals_with_the_load_pulse_and_every_kim_controller(controller):
    _compare("velocity_step", dict(controller=controller, reference=20.0, load_torque=10.0, stop_time=1.7),
             tol=TOL_SWITCH_ON_SAMPLE)


def test_fixed_step_rk4_is_the_hand_coupled_baseline():
    """bench's baseline: the same RK4 steps on the same right-hand side (the hand-coupled loop written out)."""
    from components.integrators import rk4_step

    for name, h in (("velocity_step", 1e-4), ("force_step", 2e-5)):
        over = dict(stop_time=0.02)
        model = hand_coupled_model(resolve_scenario(name, over))
        pts, samples = model.breakpoints(), set(model.breakpoints_samples())
        x = [float(v) for v in model.x0()]
        for a, b in zip(pts[:-1], pts[1:]):
            if a in samples:
                model.sample_controller(a, x)
            n = max(1, int(np.ceil((b - a) / h - 1e-9)))
            dt = (b - a) / n
            for i in range(n):
                t = a + i * dt
                u = model.command(t)
                x = rk4_step(lambda y, tt: model.rhs(tt, y, u), x, t, dt)
        new = simulate_fixed_step(resolve_scenario(name, over), h)
        np.testing.assert_allclose(new, x, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(hand_coupled_fixed_step(resolve_scenario(name, over), h), x)


def test_limits_stop_the_run():
    """A bound on a recorded signal ends the run at the end of the segment (sample interval) that crossed it."""
    res = simulate_reference(resolve_scenario("force_p_control", dict(stop_time=0.1)), limits={"cylinder.F": 100.0})
    assert res.stopped_at is not None and res.stopped_at < 0.1
    assert np.isnan(res.signals["cylinder.F"][-1])


def test_needs_no_reference_key():
    sc = load_scenario("velocity_step")
    sc.reference = ""
    res = simulate_reference(resolve_scenario(sc, dict(stop_time=0.05)))
    assert np.all(np.isfinite(res.signals["motor.omega"]))


# --- circuits the papers do not have ---------------------------------------------------------------------
def _kim_with_pid() -> object:
    """Kim & Chang's servovalve, motor and load under a digital PID on the speed (Cho's controller FMU)."""
    sc = load_scenario("velocity_step")
    sc.system.components = [c for c in sc.system.components if c.name != "controller"] + [
        ComponentSpec("controller", "PIDController", dict(kp=0.05, ki=0.3, kd=1e-4, sample_time=2e-3,
                                                          u_min=-10.0, u_max=10.0))]
    sc.system.connections = [c for c in sc.system.connections if c.dst != "controller.T_L"]
    sc.experiment.steps = {"controller": 2e-3}
    sc.parameters = {k: v for k, v in sc.parameters.items() if k != "controller"}
    return sc


def test_kim_motor_under_a_pid_equals_the_hand_coupled_form():
    # the load switches between two samples: a switch on a sample instant (0.4 s = 200 x 2 ms) is put on either
    # side of the sample by the two forms' rounding of k T_s, which moves omega by 1e-7 rad/s (3e-9 of range)
    over = dict(stop_time=0.6, reference=30.0, load_torque=5.0, load_on=0.4011)
    old = hand_coupled_model(resolve_scenario(_kim_with_pid(), over)).simulate().signals
    new = simulate_reference(resolve_scenario(_kim_with_pid(), over)).signals
    cols = [c for c in old.dtype.names if c != "time"]
    diff = max_difference(old, new, cols)
    assert max(diff.values()) <= TOL, diff
    assert np.ptp(new["motor.omega"]) > 20.0          # the loop does move the motor


def test_a_signal_source_fmu_is_the_experiment_signal():
    """The reference step as a SignalSource instance connected to the controller, not an experiment signal."""
    over = dict(stop_time=0.5, reference=30.0)
    sc = _kim_with_pid()
    sc.system.components.append(ComponentSpec("ref", "SignalSource", dict(kind=1.0, time=0.0, initial=0.0,
                                                                           final=30.0)))
    sc.system.connections.append(Connection("ref.y", "controller.r"))
    sc.experiment.inputs = {}
    sc.experiment.order = [["ref"]] + sc.experiment.order
    with_source = simulate_reference(resolve_scenario(sc, over)).signals
    with_signal = simulate_reference(resolve_scenario(_kim_with_pid(), over)).signals
    cols = [c for c in with_signal.dtype.names if c != "time"]
    assert max(max_difference(with_signal, with_source, cols).values()) == 0.0


def test_two_circuits_in_one_system_in_any_order():
    """Cho's open loop and Kim's open loop as one system, components listed against the signal flow: each
    half as its own scenario (one state vector, one evaluation order found from the connections), to the
    integration tolerance: Radau's error control now sees both halves, so the steps differ (the difference
    is 1.7e-7 of the range of motor.p_L, whose absolute tolerance is 0.1 Pa)."""
    cho, kim = load_scenario("force_step"), load_scenario("velocity_open_loop")
    rename = {"load": "rload"}
    comps = {c.name: c for c in cho.system.components}
    for c in kim.system.components:
        comps[rename.get(c.name, c.name)] = ComponentSpec(rename.get(c.name, c.name), c.fmu, dict(c.parameters))

    def ren(ref):
        inst, var = ref.split(".", 1)
        return f"{rename.get(inst, inst)}.{var}"

    sc = copy.deepcopy(cho)
    sc.system.components = [comps[n] for n in ("rload", "cylinder", "motor", "load", "servovalve", "valve")]
    sc.experiment.order = [[c.name for c in sc.system.components]]
    sc.system.connections = cho.system.connections + [Connection(ren(c.src), ren(c.dst))
                                                      for c in kim.system.connections]
    sc.experiment.inputs = dict(cho.experiment.inputs, **{"servovalve.u": Signal("step", dict(
        time=0.0, initial=0.0, final=2.0))})
    sc.experiment.outputs = cho.experiment.outputs + [ren(o) for o in kim.experiment.outputs]
    sc.parameters = {"amplitude": cho.parameters["amplitude"], "step_time": cho.parameters["step_time"]}
    over = dict(stop_time=0.3, output_interval=1e-3)
    both = simulate_reference(resolve_scenario(sc, over)).signals
    for name, outputs in (("force_step", cho.experiment.outputs), ("velocity_open_loop", kim.experiment.outputs)):
        alone = simulate_reference(resolve_scenario(name, over)).signals
        diff = {o: max_difference(alone, _col(both, ren(o), o), [o])[o] for o in outputs}
        assert max(diff.values()) <= 1e-6, (name, diff)


def _col(table, src, dst):
    out = np.zeros(table.size, dtype=[("time", "f8"), (dst, "f8")])
    out["time"], out[dst] = table["time"], table[src]
    return out


# --- wiring errors ---------------------------------------------------------------------------------------
def test_algebraic_loop_is_refused():
    """A load's force fed back into the load's own motion input: feedthrough with no state in the loop."""
    sc = load_scenario("force_step")
    sc.system.connections = [c for c in sc.system.connections if c.dst != "load.y"] + [
        Connection("load.F_load", "load.y")]
    with pytest.raises(ScenarioError, match="algebraic loop"):
        OneODE(resolve_scenario(sc))


def test_unknown_variables_and_undriven_inputs_are_named():
    sc = load_scenario("force_step")
    sc.system.connections = sc.system.connections + [Connection("cylinder.nope", "valve.p_A")]
    with pytest.raises(ScenarioError, match="Cylinder has no output 'nope'"):
        OneODE(resolve_scenario(sc))
    with pytest.raises(ScenarioError, match="nothing drives"):
        OneODE(resolve_scenario("force_step", dict(outputs=["cylinder.m_load", "valve.dvi_dt", "load.F_ext"])))


def test_all_outputs_are_the_cosimulation_columns():
    """``outputs = all``: every output and every driven input in the order the master records them."""
    from types import SimpleNamespace

    from scenarios.master import expand_outputs

    rs = resolve_scenario("velocity_step", dict(outputs="all", stop_time=0.01))
    res = simulate_reference(rs)
    desc = {c.name: SimpleNamespace(modelVariables=[SimpleNamespace(name=v.name, causality="input")
                                                    for v in adapter_class(c.fmu).INPUTS]
                                    + [SimpleNamespace(name=v.name, causality="output")
                                       for v in adapter_class(c.fmu).OUTPUTS]) for c in rs.system.components}
    expected = expand_outputs(rs.experiment.outputs, rs.system, desc, {"controller.r"})
    assert list(res.signals.dtype.names) == ["time"] + expected
    for col in expected:
        assert np.all(np.isfinite(res.signals[col])), col


# --- a circuit wired by name, against the co-simulation ----------------------------------------------
def _valve_cylinder(valve_fmu: str):
    """A valve of either kind driving the Cho cylinder and load, every port variable connected by name
    (the way a circuit of issue 21 wires work ports A and B), the command a 1 V step."""
    valve = adapter_class(valve_fmu)
    cyl = adapter_class("Cylinder")
    sc = load_scenario("force_step")
    comps = {c.name: c for c in sc.system.components}
    params = {}
    if valve_fmu == "Servovalve":   # the cylinder at the servovalve's null: p_A = p_B = P_s/2
        p_s = valve.default_values()["supply_pressure"]
        params = dict(initial_pressure_a=p_s / 2, initial_pressure_b=p_s / 2)
    sc.system.components = [ComponentSpec("valve", valve_fmu), ComponentSpec("cylinder", "Cylinder", params),
                            comps["load"]]
    outs, ins = {v.name for v in valve.OUTPUTS}, {v.name for v in valve.INPUTS}
    conns = [Connection(f"valve.{v.name}", f"cylinder.{v.name}") for v in cyl.INPUTS if v.name in outs]
    conns += [Connection(f"cylinder.{v.name}", f"valve.{v.name}") for v in cyl.OUTPUTS if v.name in ins]
    conns += [c for c in sc.system.connections if "load" in (c.src.split(".")[0], c.dst.split(".")[0])]
    sc.system.connections = conns
    command = "v_i" if valve_fmu == "ProportionalValve" else "u"
    sc.experiment.inputs = {f"valve.{command}": Signal("step", dict(time=0.0, initial=0.0, final=1.0))}
    sc.experiment.outputs = ["cylinder.p_A", "cylinder.p_B", "cylinder.y", "cylinder.F"]
    sc.experiment.headline = list(sc.experiment.outputs)
    sc.experiment.order = [["valve", "load"], ["cylinder"]]
    sc.parameters, sc.reference = {}, ""
    return sc


#: co-simulation at the papers' 0.1 ms against the one ODE, max error / range: ProportionalValve measured
#: 8.2e-6 (p_A, p_B, F; y 2.0e-6), Servovalve 5.2e-7 (every column)
VALVE_CYLINDER_TOL = {"ProportionalValve": 1e-4, "Servovalve": 1e-5}


@pytest.mark.parametrize("valve_fmu", ["ProportionalValve", "Servovalve"])
def test_valve_cylinder_circuit_is_the_cosimulation_limit(fmu_dir, valve_fmu):
    from scenarios.run import simulate

    over = dict(stop_time=0.03, step_size=1e-4)
    ref = simulate_reference(resolve_scenario(_valve_cylinder(valve_fmu), over)).signals
    co = simulate(resolve_scenario(_valve_cylinder(valve_fmu), over), fmu_dir)
    assert co.ok, co.error
    for col in ("cylinder.p_A", "cylinder.p_B", "cylinder.y", "cylinder.F"):
        rng = np.ptp(ref[col])
        assert rng > 0, col
        assert np.max(np.abs(co[col] - ref[col])) / rng <= VALVE_CYLINDER_TOL[valve_fmu], col
