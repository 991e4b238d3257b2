"""Every FMU: validated, simulated with FMPy against the physics core, state save/restore, instances, bad input."""
from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from components.adapters import FMU_NAMES
from components.cylinder import DoubleActingCylinder, default_parameters as cyl_defaults
from components.interfaces import FlowPort, TranslationalLoadPort
from components.pressure_valve import ProportionalPressureValve, default_parameters as valve_defaults
from components.servovalve import Servovalve, default_parameters as sv_defaults

from .fmu_inputs import INPUTS
from .slaves import calls, enter_initialization, initialise, instantiate, open_slave

HOSTS = Path(__file__).parent / "hosts"


@pytest.mark.parametrize("name", FMU_NAMES)
def test_validates_with_units_and_structure(fmu_dir, name):
    path = fmu_dir / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.coSimulation.canGetAndSetFMUstate
    for v in md.modelVariables:
        assert v.description, f"{name}.{v.name} has no description"
        if v.causality in ("parameter", "input"):
            assert v.start is not None, f"{name}.{v.name} has no start value"
    units = {u.name for u in md.unitDefinitions}
    assert all((v.unit in units) for v in md.modelVariables if v.unit)
    outputs = [u for u in md.outputs]
    assert outputs and all(u.dependencies == [] for u in outputs)     # no direct feedthrough
    assert len(md.initialUnknowns) == len(outputs)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_fmu_carries_its_physics(fmu_dir, name):
    """Code, parameter files and pythonfmu's runtime sit in one package named by its content hash;
    no top-level module the host could share (components, pythonfmu, the adapter's own name)."""
    with zipfile.ZipFile(fmu_dir / f"{name}.fmu") as z:
        files = set(z.namelist())
        module = z.read("resources/slavemodule.txt").decode().strip()
    package = module.rsplit("_", 1)[0]
    assert module == f"{package}_{name}" and package.startswith("hydroservo_") and len(package) == 27
    assert f"resources/{module}.py" in files
    for rel in ("parameters.py", f"adapters/{name}.py", "params/cho2001.toml", "params/kim1992.toml",
                "_pythonfmu/fmi2slave.py"):
        assert f"resources/{package}/{rel}" in files
    top = {f.split("/")[1] for f in files if f.startswith("resources/")}
    assert top == {package, f"{module}.py", "slavemodule.txt"}


_slave = open_slave
_init = initialise


def test_valve_fmu_equals_physics(fmu_dir):
    s, vr = _slave(fmu_dir, "ProportionalValve")
    _init(s, vr, inputs={"v_i": 4.0, "p_A": 3.8e6, "p_B": 3.2e6})
    phys = ProportionalPressureValve(valve_defaults())
    x = (0.0, 0.0)
    for n in range(50):
        s.doStep(n * 1e-4, 1e-4)
        x = phys.spool_step(x, 4.0, 3.8e6, 3.2e6, 1e-4)
    got = s.getReal([vr["x_s"], vr["Q_A"], vr["dQA_dpA"]])
    f = phys.flows(x[0], 3.8e6, 3.2e6)
    assert got == [x[0], f.q_a, f.dq_a_dp_a]
    s.terminate()
    s.freeInstance()


def test_cylinder_fmu_equals_physics(fmu_dir):
    s, vr = _slave(fmu_dir, "Cylinder")
    inputs = {"Q_A": 1e-5, "Q_B": -1e-5, "dQA_dpA": -1e-10, "dQB_dpB": -1e-10, "p_A_lin": 3.5e6,
              "p_B_lin": 3.5e6, "k_load": 6.45e6}
    _init(s, vr, inputs=inputs)
    phys = DoubleActingCylinder(cyl_defaults())
    x = phys.initial_state()
    qa, qb = FlowPort(1e-5, -1e-10, 3.5e6), FlowPort(-1e-5, -1e-10, 3.5e6)
    load = TranslationalLoadPort(0.0, 6.45e6)
    for n in range(20):
        s.doStep(n * 1e-4, 1e-4)
        x = phys.step(x, 1e-4, qa, qb, load)
    # the FMU steps with the compiled kernel, whose balanced exponential is its own (scipy's expm in the Python
    # form): equal to 1e-11 of each state's scale (the pressures' range, the stroke, 0.1 m/s; measured 1.3e-13),
    # as tests/physics/kernels_test.py bounds one step
    got = s.getReal([vr["p_A"], vr["p_B"], vr["y"], vr["v"]])
    scales = (7e6, 7e6, phys.stroke, 0.1)
    assert all(abs(g - float(w)) <= 1e-11 * sc for g, w, sc in zip(got, x, scales)), (got, list(x))
    s.terminate()
    s.freeInstance()


def test_simulate_fmu_servovalve(fmu_dir):
    """FMPy's own simulate_fmu drives the servovalve; x_v is the first-order step response."""
    res = fmpy.simulate_fmu(str(fmu_dir / "Servovalve.fmu"), stop_time=0.5, step_size=1e-3, output_interval=0.1,
                            start_values={"u": 2.0, "p_A": 4e6, "p_B": 3e6})
    p = sv_defaults()
    expected = p.current_gain * 2.0 * (1 - np.exp(-res["time"] / p.time_constant))
    assert np.allclose(res["x_v"], expected, rtol=1e-9, atol=1e-15)
    sv = Servovalve(p)
    f = sv.flows(res["x_v"][-1], 4e6, 3e6)
    assert (res["Q_A"][-1], res["Q_B"][-1]) == (pytest.approx(f.q_a, rel=1e-12), pytest.approx(f.q_b, rel=1e-12))
    assert res["Q_L"][-1] == pytest.approx(0.5 * (f.q_a - f.q_b), rel=1e-12)


@pytest.mark.parametrize("name, inputs", [(n, i) for n, i in INPUTS.items() if i])
def test_state_save_restore_is_bit_identical(fmu_dir, name, inputs, fmi):
    s, vr = _slave(fmu_dir / "fmi3" if fmi == 3 else fmu_dir, name)
    f = calls(s)
    _init(s, vr, inputs=inputs)
    outs = [v for k, v in vr.items() if k not in inputs and not (fmi == 3 and v == 0)]   # FMI 3.0: vr 0 is time
    h = 1e-3
    for n in range(7):
        s.doStep(n * h, h)
    state = f.get_state()
    blob = f.serialize(state)
    first = []
    for n in range(7, 20):
        s.doStep(n * h, h)
        first.append(f.get(outs))
    f.set_state(state)
    again = []
    for n in range(7, 20):
        s.doStep(n * h, h)
        again.append(f.get(outs))
    assert again == first
    restored = f.deserialize(blob)
    f.set_state(restored)
    s.doStep(7 * h, h)
    assert f.get(outs) == first[0]
    f.free_state(state)
    s.terminate()
    s.freeInstance()


def test_instances_coexist(fmu_dir):
    """Two valves with different commands and a servovalve in one process do not share state."""
    a, vra = _slave(fmu_dir, "ProportionalValve", "a")
    b, vrb = _slave(fmu_dir, "ProportionalValve", "b")
    c, vrc = _slave(fmu_dir, "Servovalve", "c")
    _init(a, vra, inputs={"v_i": 5.0, "p_A": 3.5e6, "p_B": 3.5e6})
    _init(b, vrb, params={"spool_damping": 1000.0}, inputs={"v_i": -2.0, "p_A": 3.5e6, "p_B": 3.5e6})
    _init(c, vrc, inputs={"u": 1.0})
    for n in range(30):
        for s in (a, b, c):
            s.doStep(n * 1e-3, 1e-3)
    xa, xb = a.getReal([vra["x_s"]])[0], b.getReal([vrb["x_s"]])[0]
    pa = ProportionalPressureValve(valve_defaults())
    pb = ProportionalPressureValve(valve_defaults(spool_damping=1000.0))
    ya, yb = (0.0, 0.0), (0.0, 0.0)
    for _ in range(30):
        ya = pa.spool_step(ya, 5.0, 3.5e6, 3.5e6, 1e-3)
        yb = pb.spool_step(yb, -2.0, 3.5e6, 3.5e6, 1e-3)
    assert (xa, xb) == (ya[0], yb[0])
    assert c.getReal([vrc["x_v"]])[0] > 0
    for s in (a, b, c):
        s.terminate()
        s.freeInstance()


@pytest.mark.parametrize("name, param, value, text", [
    ("ProportionalValve", "spool_mass", 0.0, "spool_mass = 0 kg"),
    ("ProportionalValve", "supply_pressure", -1.0, "supply_pressure = -1 Pa"),
    ("Cylinder", "dead_volume_a", -1e-5, "dead_volume_a = -1e-05 m3"),
    ("Cylinder", "bulk_modulus", 0.0, "bulk_modulus = 0 Pa"),
    ("Cylinder", "stroke", -1e-3, "stroke = -0.001 m"),
    ("Cylinder", "area_a", 0.0, "area_a = 0 m2"),
    ("GearMotor", "rotor_inertia", 0.0, "rotor_inertia = 0 kg.m2"),
    ("GearMotor", "volume", -1.0, "volume = -1 m3"),
    ("Servovalve", "tank_pressure", 8e6, "must exceed tank_pressure"),
    ("PIDController", "sample_time", 0.0, "sample_time = 0 s"),
    ("StateFeedbackController", "sample_time", -5e-3, "sample_time = -0.005 s"),
])
def test_bad_parameters_give_an_error_with_message(fmu_dir, name, param, value, text, fmi):
    folder = fmu_dir / "fmi3" if fmi == 3 else fmu_dir
    s, vr = _slave(folder, name)
    other, vr_other = _slave(folder, "Servovalve", "other")
    _init(other, vr_other, inputs={"u": 1.0})
    messages = []
    instantiate(s, messages)
    enter_initialization(s)
    calls(s).set([vr[param]], [value])
    with pytest.raises(FMICallException) as exc:
        s.exitInitializationMode()
    assert exc.value.status == 3                       # fmi2Error/fmi3Error, not fatal
    assert any(st == 3 and text in m for st, m in messages), messages
    with pytest.raises(FMICallException):              # the instance refuses to go on ...
        s.doStep(0.0, 1e-3)
    s.freeInstance()                                   # ... and frees without harming the process
    other.doStep(0.0, 1e-3)                            # another instance goes on
    other.terminate()
    other.freeInstance()


@pytest.mark.parametrize("value", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_input_gives_error_not_nan(fmu_dir, value, fmi):
    s, vr = _slave(fmu_dir / "fmi3" if fmi == 3 else fmu_dir, "Cylinder")
    messages = []
    _init(s, vr, messages=messages)
    s.doStep(0.0, 1e-4)
    calls(s).set([vr["Q_A"]], [value])
    with pytest.raises(FMICallException) as exc:
        s.doStep(1e-4, 1e-4)
    assert exc.value.status == 3
    assert any("Q_A" in m and "m3/s" in m for _, m in messages), messages
    s.freeInstance()


BLOCK_PROJECT = HOSTS / "block_project.py"   # a host script run in a fresh process


def test_fmu_runs_where_the_project_is_not_importable(fmu_dir, tmp_path, fmi):
    """A fresh process in an unrelated folder in which importing ``components``, ``pythonfmu`` or
    ``pythonfmu3`` fails: the FMU (either edition) runs on its bundled code alone, and the same FMU
    without its bundled package does not."""
    import shutil
    fmu_dir = fmu_dir / "fmi3" if fmi == 3 else fmu_dir
    gutted = tmp_path / "GearMotor.fmu"
    with zipfile.ZipFile(fmu_dir / "GearMotor.fmu") as zin, zipfile.ZipFile(gutted, "w") as zout:
        for item in zin.infolist():
            if not item.filename.startswith("resources/hydroservo_") or item.filename.endswith(".py") and \
                    item.filename.count("/") == 1:
                zout.writestr(item, zin.read(item.filename))
    shutil.copy(fmu_dir / "GearMotor.fmu", tmp_path / "whole.fmu")
    code = BLOCK_PROJECT.read_text() + (
        "import fmpy\n"
        "r = fmpy.simulate_fmu(sys.argv[1], stop_time=0.1, step_size=1e-4, start_values={'Q_A': 1e-4, 'Q_B': -1e-4})\n"
        "assert not any('components' in m or m in ('pythonfmu', 'pythonfmu3') for m in sys.modules), sorted(sys.modules)\n"
        "print(r['omega'][-1])\n"
    )
    env = {k: v for k, v in __import__("os").environ.items() if k != "PYTHONPATH"}
    run = lambda fmu: subprocess.run([sys.executable, "-c", code, str(fmu)], cwd=tmp_path, capture_output=True,
                                     text=True, env=env, timeout=120)
    whole = run(tmp_path / "whole.fmu")
    assert whole.returncode == 0, whole.stderr
    assert float(whole.stdout.strip().splitlines()[-1]) > 1.0          # the motor turns under Q_A = -Q_B = 1e-4 m3/s
    broken = run(gutted)
    assert broken.returncode != 0 and "instantiate" in broken.stderr


EXIT_SCRIPT = HOSTS / "exit_cleanly.py"   # a host script run in a fresh process


def test_host_process_exits_cleanly(fmu_dir):
    """pythonfmu alone corrupts the heap at exit now and then (seen in 10-30 % of such runs); the guard
    releases its Python state first.  Several FMU libraries, a failed instance, instances freed in
    initialisation mode: the process must end with its own exit code every time."""
    codes = [subprocess.run([sys.executable, str(EXIT_SCRIPT), str(fmu_dir)], capture_output=True,
                            timeout=120).returncode for _ in range(8)]
    assert codes == [3] * 8


def test_error_then_restore_a_saved_state(fmu_dir, fmi):
    """After the error the instance refuses steps, but restoring a saved state brings it back (FMI 2.0 and
    3.0 allow it) to exactly where it was: the next step equals that of an instance that never failed."""
    folder = fmu_dir / "fmi3" if fmi == 3 else fmu_dir
    s, vr = _slave(folder, "Cylinder", "failing")
    ok, _ = _slave(folder, "Cylinder", "healthy")
    f, g = calls(s), calls(ok)
    inputs = INPUTS["Cylinder"]
    _init(s, vr, inputs=inputs)
    _init(ok, vr, inputs=inputs)
    s.doStep(0.0, 1e-4)
    ok.doStep(0.0, 1e-4)
    state = f.get_state()
    f.set([vr["Q_A"]], [float("nan")])
    with pytest.raises(FMICallException):
        s.doStep(1e-4, 1e-4)
    with pytest.raises(FMICallException):
        s.doStep(1e-4, 1e-4)
    f.set_state(state)
    s.doStep(1e-4, 1e-4)
    ok.doStep(1e-4, 1e-4)
    outs = [vr[k] for k in ("p_A", "p_B", "y", "v")]
    expected = g.get(outs)
    assert f.get(outs) == expected
    assert expected[0] != inputs["p_A_lin"]              # the chamber pressure moved: the step did something
    for x in (s, ok):
        x.terminate()
        x.freeInstance()


def test_categories_do_not_hide_errors_and_a_foreign_state_is_refused(fmu_dir):
    """Debug logging restricted to some categories still lets the guard see an adapter's error; a gear
    motor's state given to a cylinder is refused with fmi2Error (not fatal) and a reset brings it back."""
    v, vrv = _slave(fmu_dir, "ProportionalValve", "cat")
    v.instantiate()
    v.setDebugLogging(True, ["logStatusWarning"])
    v.setupExperiment(startTime=0.0)
    v.enterInitializationMode()
    v.setReal([vrv["spool_mass"]], [0.0])
    with pytest.raises(FMICallException) as exc:
        v.exitInitializationMode()
    assert exc.value.status == 3
    v.freeInstance()
    c, vrc = _slave(fmu_dir, "Cylinder", "cyl")
    m, vrm = _slave(fmu_dir, "GearMotor", "motor")
    _init(c, vrc)
    _init(m, vrm)
    foreign = m.getFMUstate()
    with pytest.raises(FMICallException) as exc:
        c.setFMUstate(foreign)
    assert exc.value.status == 3
    c.reset()
    c.setupExperiment(startTime=0.0)
    c.enterInitializationMode()
    c.exitInitializationMode()
    c.doStep(0.0, 1e-4)
    for x in (c, m):
        x.terminate()
    m.freeFMUstate(foreign)
    for x in (c, m):
        x.freeInstance()
