"""Master semantics: ordering, multi-rate sampling instants and hold, errors that lose nothing."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from scenarios.catalogue import load_scenario, resolve_scenario, scenario_names
from scenarios.master import Master
from scenarios.model import ComponentSpec, Connection, Experiment, ScenarioError, Signal, SystemStructure
from scenarios.run import run_to_files, simulate
from scenarios.ssp import read_ssd, validate, write_ssd


def _pid_load_system(kp=1.0, ts=1e-3):
    """A PID whose measurement is a rotational load's torque: algebraic, so every value is predictable."""
    comps = [ComponentSpec("controller", "PIDController", {"kp": kp, "sample_time": ts, "u_min": -1e9,
                                                           "u_max": 1e9}),
             ComponentSpec("load", "RotationalLoad", {"damping": 1.0})]
    conns = [Connection("load.T_L", "controller.y"), Connection("controller.u", "load.omega")]
    return SystemStructure("probe", comps, conns)


def _exp(order, steps=None, h=1e-4, stop=3e-3):
    return Experiment(stop_time=stop, step_size=h, order=order, steps=steps or {},
                      inputs={"controller.r": Signal("constant", {"value": 1.0})},
                      outputs=["controller.u", "load.T_L"])


def test_gauss_seidel_order_is_visible(fmu_dir):
    """controller before load: the load sees u_k in the same macro step; in Jacobi one step later.

    P control of a pure damper (T_L = b u, y = T_L, r = 1, K_p = b = 1): u_k = 1 - T_L(t_k).  The
    controller's first sample is already its output after initialisation (FMI: outputs hold their t0
    values), so in both orders the load applies u_0 = 1 in the first step."""
    gs = Master(_pid_load_system(ts=1e-4), _exp([["controller"], ["load"]]), fmu_dir).run()
    jac = Master(_pid_load_system(ts=1e-4), _exp([["controller", "load"]]), fmu_dir).run()
    assert gs.ok and jac.ok
    # GS: T_L(t_{k+1}) = u_k = 1 - T_L(t_k): 0, 1, 0, 1, ...
    assert gs["load.T_L"][:5] == pytest.approx([0.0, 1.0, 0.0, 1.0, 0.0])
    # Jacobi: T_L(t_{k+1}) = u_{k-1} = 1 - T_L(t_{k-1}): 0, 1, 1, 0, 0, 1, ...
    assert jac["load.T_L"][:6] == pytest.approx([0.0, 1.0, 1.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("controller_step", [1e-4, 1e-3])
def test_multi_rate_samples_at_its_instants_and_holds(fmu_dir, controller_step):
    exp = _exp([["controller"], ["load"]], steps={"controller": controller_step}, stop=5e-3)
    r = Master(_pid_load_system(ts=1e-3), exp, fmu_dir).run()
    assert r.ok
    u = r["controller.u"]
    t = r.time
    # the first sample is the output from initialisation on; the held output changes only right
    # after the 1 ms instants
    assert u[0] == u[1] == pytest.approx(1.0)
    changes = t[1:][np.abs(np.diff(u)) > 0]
    assert np.allclose(changes, [1.1e-3, 2.1e-3, 3.1e-3, 4.1e-3][:len(changes)])
    assert len(changes) >= 3


def test_zoh_coupling_drops_the_jacobian_terms(fmu_dir):
    rs = resolve_scenario("force_step", dict(stop_time=0.01, coupling="zoh"))
    m = Master(rs.system, rs.experiment, fmu_dir, "zoh")
    cyl = m.instances["cylinder"]
    assert not any(n.startswith("dQ") or n in ("k_load", "b_load") for n, _ in cyl.inputs)
    assert m.run().ok


@pytest.mark.parametrize("name", scenario_names())
def test_scenario_files_validate(name):
    sc = load_scenario(name)
    assert validate(sc.source.replace("experiments", "systems").rsplit("/", 1)[0] + f"/{sc.system.name}.ssd") == []
    assert sc.description and sc.experiment.headline


def test_ssd_round_trip(tmp_path):
    s = read_ssd(__import__("scenarios").catalogue.SYSTEM_DIR / "cho_force_loop.ssd")
    s.components[0].parameters["spool_damping"] = 1234.5
    write_ssd(s, tmp_path / "SystemStructure.ssd", {})
    assert validate(tmp_path / "SystemStructure.ssd") == []
    back = read_ssd(tmp_path / "SystemStructure.ssd")
    assert back.components[0].parameters == {"spool_damping": 1234.5}
    assert back.connections == s.connections


@pytest.mark.parametrize("overrides, text", [
    (dict(bogus=1), "unknown setting 'bogus'; valid:"),
    ({"nope.kp": 1}, "unknown component 'nope'"),
    ({"valve.nope": 1}, "has no parameter 'nope'; valid:"),
    (dict(amplitude="x"), "not a number"),
    (dict(step_size=-1), "step_size"),
    (dict(coupling="tlm"), "unknown coupling"),
])
def test_bad_settings_name_what_is_wrong(fmu_dir, overrides, text):
    with pytest.raises(ScenarioError, match=text):
        simulate(resolve_scenario("force_step", overrides), fmu_dir)


def test_unknown_scenario():
    with pytest.raises(ScenarioError, match="unknown scenario 'x'; valid: .*force_step"):
        load_scenario("x")


def test_missing_fmu(tmp_path):
    with pytest.raises(ScenarioError, match="missing FMU .*ProportionalValve.fmu"):
        simulate(resolve_scenario("force_step", {}), tmp_path)


def test_invalid_fmu(tmp_path, fmu_dir):
    import shutil
    for f in fmu_dir.glob("*.fmu"):
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "Cylinder.fmu").write_bytes(b"not a zip")
    with pytest.raises(ScenarioError, match="invalid FMU .*Cylinder.fmu"):
        simulate(resolve_scenario("force_step", {}), tmp_path)


def test_failure_mid_run_keeps_every_row(fmu_dir, tmp_path):
    """A NaN input at t = 5 ms stops the run there; the CSV holds the rows up to it."""
    rs = resolve_scenario("force_step", dict(stop_time=0.02))
    rs.experiment.inputs["valve.v_i"] = Signal("table", {"times": [0.0, 0.005, 0.005, 1.0],
                                                         "values": [5.0, 5.0, float("nan"), float("nan")]})
    result = simulate(rs, fmu_dir)
    assert not result.ok
    assert result.failed_instance == "valve"
    assert result.failed_at == pytest.approx(0.005)
    assert "v_i = nan V" in result.error
    assert result.time[-1] == pytest.approx(0.005)
    assert np.all(np.isfinite(result["cylinder.F"]))
    from scenarios.run import write_csv
    write_csv(result, tmp_path / "x.csv")
    rows = list(csv.reader((tmp_path / "x.csv").open()))
    assert rows[0][0] == "time" and len(rows) - 1 == result.signals.size == 51
    meta = json.loads((tmp_path / "x.meta.json").read_text())
    assert meta["units"]["cylinder.F"] == "N" and "valve" in meta["error"]


def test_run_to_files_writes_csv_and_png(fmu_dir, tmp_path):
    r = run_to_files("velocity_open_loop", tmp_path, dict(stop_time=0.05), fmu_dir, show_progress=False)
    assert r.ok
    assert (tmp_path / "velocity_open_loop.csv").exists() and (tmp_path / "velocity_open_loop.png").exists()


@pytest.mark.parametrize("name, stop, over", [
    ("velocity_step", 0.02, {}), ("force_step", 0.01, {}), ("position_pid", 0.01, {}),
    # a controller step far beyond the run (k = 1e34 plant steps: overflowed the C int to 0, n % 0 was SIGFPE)
    ("position_pid", 0.005, {"controller.step": 1e30}), ("velocity_step", 0.005, {"controller.step": 1e30}),
    ("force_step", 0.003, {"output_interval": 1e30})])
def test_compiled_loop_gives_the_python_loops_results_to_the_bit(fmu_dir, monkeypatch, name, stop, over):
    """scenarios/native/step_loop.c makes the Python loop's calls in the same order with the same arithmetic:
    every recorded value is the same float (multi-rate controllers, signals and Jacobi groups included)."""
    from scenarios.steploop import ENV, macro_steps_function

    if macro_steps_function() is None:
        pytest.skip("no C compiler: the master runs its Python loop only")
    rs = resolve_scenario(name, dict(over, stop_time=stop))
    compiled = simulate(rs, fmu_dir)
    monkeypatch.setenv(ENV, "python")
    assert macro_steps_function() is None
    plain = simulate(rs, fmu_dir)
    assert compiled.ok and plain.ok
    assert compiled.signals.dtype == plain.signals.dtype and compiled.signals.size == plain.signals.size
    for column in plain.signals.dtype.names:
        assert np.array_equal(compiled[column], plain[column]), column


def test_compiled_loop_fails_where_the_python_loop_does(fmu_dir, monkeypatch):
    """The same NaN input as above: the same instance, time, message and rows from both loops."""
    from scenarios.steploop import ENV

    rs = resolve_scenario("force_step", dict(stop_time=0.02))
    rs.experiment.inputs["valve.v_i"] = Signal("table", {"times": [0.0, 0.005, 0.005, 1.0],
                                                         "values": [5.0, 5.0, float("nan"), float("nan")]})
    compiled = simulate(rs, fmu_dir)
    monkeypatch.setenv(ENV, "python")
    plain = simulate(rs, fmu_dir)
    assert (compiled.error, compiled.failed_at, compiled.failed_instance) == \
           (plain.error, plain.failed_at, plain.failed_instance)
    assert compiled.signals.size == plain.signals.size
    assert np.array_equal(compiled["cylinder.F"], plain["cylinder.F"])
