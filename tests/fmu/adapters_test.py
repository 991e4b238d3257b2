"""What the adapter base (components/adapters/base.py) owes every host, on every FMU and both editions:
a restored FMU state runs with the parameters it was taken with, SignalSource keeps its ``rate``
parameter, and outputs read in initialisation mode are those the FMU holds right after the exit."""
from __future__ import annotations

import importlib

import pytest
from fmpy.fmi1 import FMICallException

from components.adapters import FMU_NAMES

from .fmu_inputs import INPUTS
from .slaves import calls, enter_initialization, initialise, instantiate, open_slave

#: SignalSource's own start: a sine (its output moves)
SOURCE = {"kind": 3.0, "amplitude": 2.0, "frequency": 5.0}
#: per FMU, a parameter that shapes every step and another value for it
CHANGED = {
    "ProportionalValve": ("spool_damping", 3000.0),
    "Cylinder": ("bulk_modulus", 9e8),
    "TranslationalLoad": ("stiffness", 1e6),
    "Servovalve": ("time_constant", 0.05),
    "GearMotor": ("volume", 4e-5),
    "RotationalLoad": ("damping", 0.5),
    "PIDController": ("kp", 5e-3),
    "StateFeedbackController": ("omega_c", 80.0),
    "SignalSource": ("frequency", 7.0),
}
H = 1e-3


def _folder(fmu_dir, fmi):
    return fmu_dir / "fmi3" if fmi == 3 else fmu_dir


def _outputs(name):
    cls = getattr(importlib.import_module(f"components.adapters.{name}"), name)
    return [v.name for v in cls.OUTPUTS]


def _start(name):
    return (dict(SOURCE), {}) if name == "SignalSource" else ({}, dict(INPUTS[name]))


def _run(s, vr, name, first, last):
    """Step ``s`` (an FMU ``name``) from step ``first`` to ``last`` and return the outputs after each step."""
    f, outs = calls(s), [vr[o] for o in _outputs(name)]
    rows = []
    for n in range(first, last):
        s.doStep(n * H, H)
        rows.append(f.get(outs))
    return rows


def _close(*slaves):
    for s in slaves:
        s.terminate()
        s.freeInstance()


@pytest.mark.parametrize("how", ["other_instance", "after_reset"])
@pytest.mark.parametrize("name", FMU_NAMES)
def test_a_restored_state_runs_with_its_own_parameters(fmu_dir, name, how, fmi):
    """A state taken with a changed parameter (Servovalve: time_constant 0.05 s instead of 0.24 s), set into
    an instance initialised with the default (another instance, or the same one after fmiReset), continues
    exactly as a fresh instance with the changed parameter stepped the same way."""
    folder = _folder(fmu_dir, fmi)
    param, value = CHANGED[name]
    params, inputs = _start(name)
    changed = dict(params, **{param: value})
    ref, vr = open_slave(folder, name, "ref")
    initialise(ref, vr, changed, inputs)
    expected = _run(ref, vr, name, 0, 30)[5:]
    plain, _ = open_slave(folder, name, "plain")
    initialise(plain, vr, params, inputs)
    assert _run(plain, vr, name, 0, 30)[5:] != expected          # the parameter matters: the test can fail

    a, _ = open_slave(folder, name, "a")
    fa = calls(a)
    initialise(a, vr, changed, inputs)
    _run(a, vr, name, 0, 5)
    state = fa.get_state()
    blob = fa.serialize(state)
    fa.free_state(state)
    if how == "after_reset":
        a.reset()
        b = a
    else:
        b, _ = open_slave(folder, name, "b")
        instantiate(b)
    fb = calls(b)
    enter_initialization(b)
    for k, v in {**params, **inputs}.items():
        fb.set([vr[k]], [v])
    b.exitInitializationMode()
    restored = fb.deserialize(blob)
    fb.set_state(restored)
    assert fb.get([vr[param]]) == [value]
    got = _run(b, vr, name, 5, 30)
    for g, e in zip(got, expected):
        assert g == pytest.approx(e, rel=1e-12, abs=1e-300)
    fb.free_state(restored)
    _close(*{ref, plain, a, b})


def test_signal_source_keeps_its_rate_parameter_and_its_state(fmu_dir, fmi):
    """SignalSource's ``rate`` (the ramp slope) reads back as set after initialisation, and its state
    survives get, serialise, deserialise and set: the run goes on as one never interrupted."""
    folder = _folder(fmu_dir, fmi)
    ramp = {"kind": 2.0, "initial": 1.0, "rate": 2.0, "start": 0.004, "stop": 0.02}
    s, vr = open_slave(folder, "SignalSource", "ramp")
    f = calls(s)
    initialise(s, vr, ramp)
    assert f.get([vr["rate"]]) == [2.0]
    outs = [vr["y"], vr["dy_dt"]]
    for n in range(6):
        s.doStep(n * H, H)
    assert f.get([vr["rate"]]) == [2.0]
    state = f.get_state()
    blob = f.serialize(state)
    uninterrupted = []
    for n in range(6, 25):
        s.doStep(n * H, H)
        uninterrupted.append(f.get(outs))
    assert uninterrupted[0] == [1.0 + 2.0 * 0.003, 2.0] and uninterrupted[-1] == [1.0 + 2.0 * 0.016, 0.0]
    restored = f.deserialize(blob)
    f.set_state(restored)
    again = []
    for n in range(6, 25):
        s.doStep(n * H, H)
        again.append(f.get(outs))
    assert again == uninterrupted
    assert f.get([vr["rate"]]) == [2.0]
    f.free_state(state)
    f.free_state(restored)
    _close(s)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_outputs_in_initialisation_mode_are_those_after_exit(fmu_dir, name, fmi):
    """Every output read after enterInitializationMode equals its value right after the exit, given the
    parameters and inputs set so far; reading first and setting more afterwards is followed too."""
    folder = _folder(fmu_dir, fmi)
    params, inputs = _start(name)
    param, value = CHANGED[name]
    s, vr = open_slave(folder, name, "init")
    f = calls(s)
    outs = [vr[o] for o in _outputs(name)]
    instantiate(s)
    enter_initialization(s)
    for k, v in {**params, **inputs}.items():
        f.set([vr[k]], [v])
    f.get(outs)                                  # read before the last parameter is set
    f.set([vr[param]], [value])
    during = f.get(outs)
    s.exitInitializationMode()
    after = f.get(outs)
    assert during == after
    fresh, _ = open_slave(folder, name, "fresh")
    initialise(fresh, vr, dict(params, **{param: value}), inputs)
    assert f.get(outs) == calls(fresh).get(outs)
    if name in ("SignalSource", "PIDController", "ProportionalValve", "Cylinder", "StateFeedbackController"):
        assert any(v != 0.0 for v in during)     # outputs that start away from 0: the check can fail
    _close(s, fresh)


def test_a_step_source_at_t0_gives_its_final_value_in_initialisation_mode(fmu_dir, fmi):
    """What FMPy's container reads before its FMUs leave initialisation: a step at t = 0 is already up."""
    s, vr = open_slave(_folder(fmu_dir, fmi), "SignalSource", "step")
    f = calls(s)
    instantiate(s)
    enter_initialization(s)
    f.set([vr["kind"], vr["initial"], vr["final"], vr["time"]], [1.0, 0.0, 50.0, 0.0])
    assert f.get([vr["y"], vr["dy_dt"]]) == [50.0, 0.0]
    s.exitInitializationMode()
    assert f.get([vr["y"]]) == [50.0]
    _close(s)


def test_a_bad_parameter_read_in_initialisation_mode_still_fails_cleanly_at_exit(fmu_dir, fmi):
    """Outputs read in initialisation mode with a parameter the FMU refuses: the read succeeds (start
    values), nothing is logged yet, and the exit reports fmiError with the message naming the parameter."""
    s, vr = open_slave(_folder(fmu_dir, fmi), "ProportionalValve", "bad")
    f = calls(s)
    messages = []
    instantiate(s, messages)
    enter_initialization(s)
    f.set([vr["spool_mass"]], [0.0])
    assert f.get([vr["x_s"], vr["Q_A"]]) == [0.0, 0.0]
    assert not any(st >= 3 for st, _ in messages), messages
    with pytest.raises(FMICallException) as exc:
        s.exitInitializationMode()
    assert exc.value.status == 3
    assert any(st == 3 and "spool_mass = 0 kg" in m for st, m in messages), messages
    s.freeInstance()


def test_a_state_from_initialisation_mode_restores(fmu_dir, fmi):
    """A state taken before the exit (nothing built yet) can be taken and set again: set into a running
    instance it brings the instance back to initialisation mode (an FMU state includes the mode it was taken
    in, as in the Modelica Association's Reference-FMUs), and the exit then leaves it as the first exit would
    have, with the state's parameters and inputs."""
    folder = _folder(fmu_dir, fmi)
    s, vr = open_slave(folder, "Servovalve", "early")
    f = calls(s)
    instantiate(s)
    enter_initialization(s)
    f.set([vr["time_constant"], vr["u"]], [0.05, 2.0])
    early = f.get_state()
    s.exitInitializationMode()
    for n in range(5):
        s.doStep(n * H, H)
    f.set_state(early)
    s.exitInitializationMode()
    got = _run(s, vr, "Servovalve", 0, 10)
    ref, _ = open_slave(folder, "Servovalve", "ref")
    initialise(ref, vr, {"time_constant": 0.05}, {"u": 2.0})
    assert got == _run(ref, vr, "Servovalve", 0, 10)
    f.free_state(early)
    _close(s, ref)


def test_a_running_state_restored_in_initialisation_mode_stands_after_the_exit(fmu_dir, fmi):
    """A state taken after 5 steps, set into the same instance after fmiReset while it is in initialisation
    mode (with other parameters set there): the instance is in step mode again (the mode the state was taken
    in) and goes on from the state, as the instance it was taken from; an exit is then refused."""
    folder = _folder(fmu_dir, fmi)
    s, vr = open_slave(folder, "Servovalve", "again")
    ref, _ = open_slave(folder, "Servovalve", "ref")
    f = calls(s)
    for x in (s, ref):
        initialise(x, vr, {"time_constant": 0.05}, {"u": 2.0})
        _run(x, vr, "Servovalve", 0, 5)
    state = f.get_state()
    s.reset()
    enter_initialization(s)
    f.set([vr["time_constant"], vr["u"]], [0.24, -1.0])
    f.set_state(state)
    assert f.get([vr["x_v"]]) == calls(ref).get([vr["x_v"]])
    from fmpy.fmi1 import FMICallException

    with pytest.raises(FMICallException):
        s.exitInitializationMode()
    assert _run(s, vr, "Servovalve", 5, 15) == _run(ref, vr, "Servovalve", 5, 15)
    f.free_state(state)
    _close(s, ref)
