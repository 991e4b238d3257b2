"""The native step (components/native/guard_common.h, "the native step"; components/native/kernels.c,
``hs_native_*``) against the adapters' own steps in Python.

Every FMU has a compiled step (a sampled controller's between its samples) and steps in C on
the guard's exchange block without entering Python, once its own first step has written the native memory; its
Python attributes are brought up to date before any other call into Python.  Here two instances of each play
the same seeded sequence (exchange_test's: input changes, steps, reads of outputs, inputs and parameters, FMU
states taken and restored, resets, terminate), plus steps of changing sizes, one with the native step (the
default) and one with ``HYDROSERVO_NATIVE_STEP=0``: every read must be equal to the bit.  Then: the native step
is the path a step takes; a step it declines is taken in Python, which says why; FMI 3.0's clock after native
steps; an instance freed and instantiated again from the pool.
"""
from __future__ import annotations

import os
import sys
import zlib

import pytest

from tests.fmu.exchange_test import STEP, _as_bits, _outputs, _play, _script, assert_same_reads
from tests.fmu.fmu_inputs import INPUTS
from tests.fmu.slaves import calls, enter_initialization, instantiate, open_slave

NATIVE_FMUS = ["Cylinder", "ProportionalValve", "TranslationalLoad", "SignalSource", "GearMotor", "Servovalve",
               "RotationalLoad", "PIDController", "StateFeedbackController"]


def _start(edition, name, instance, native: bool, messages=None):
    os.environ["HYDROSERVO_NATIVE_STEP"] = "1" if native else "0"   # read at the link (instantiation, reset)
    try:
        s, vr = open_slave(edition.dir, name, instance)
        instantiate(s, messages)
        enter_initialization(s)
        s.exitInitializationMode()
    finally:
        os.environ.pop("HYDROSERVO_NATIVE_STEP", None)
    return s, vr


def _with_native(native: bool, fn, *args):
    """``fn(*args)`` with HYDROSERVO_NATIVE_STEP set as ``native`` (a reset inside links again)."""
    os.environ["HYDROSERVO_NATIVE_STEP"] = "1" if native else "0"
    try:
        return fn(*args)
    finally:
        os.environ.pop("HYDROSERVO_NATIVE_STEP", None)


@pytest.mark.parametrize("name", NATIVE_FMUS)
def test_the_native_step_reads_what_the_python_step_reads(edition, name):
    script = _script(zlib.crc32(name.encode()) + 11 * edition.fmi, 200)
    fast, vr = _start(edition, name, "native_on", True)
    plain, _ = _start(edition, name, "native_off", False)
    try:
        got = _with_native(True, _play, fast, vr, name, script)
        want = _with_native(False, _play, plain, vr, name, script)
    finally:
        fast.freeInstance()
        plain.freeInstance()
    assert_same_reads(got, want, name, edition)


def _steps_of_changing_size(s, vr, name):
    """Steps whose sizes differ (the last bits of t_(k+1) - t_k, halves, a size seen before, five sizes: more
    than the valve keeps discretisations of), inputs changed between them, every output read after each."""
    c = calls(s)
    outs = [vr[n] for n in sorted(_outputs(s))]
    in_vrs = [vr[k] for k in INPUTS[name]]
    sizes = [STEP, 0.1 + STEP - 0.1, STEP / 2, STEP, 3 * STEP, 2 * STEP, STEP / 4, STEP, 0.1 + STEP - 0.1]
    t, reads = 0.0, []
    for k, h in enumerate(sizes * 3):
        if in_vrs and k % 4 == 1:
            c.set(in_vrs[:1], [list(INPUTS[name].values())[0] * (1.0 + 0.01 * k)])
        s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        t += h
        reads.append(("out", list(c.get(outs))))
    return reads


@pytest.mark.parametrize("name", NATIVE_FMUS)
def test_steps_of_changing_size_read_what_the_python_step_reads(edition, name):
    fast, vr = _start(edition, name, "sizes_on", True)
    plain, _ = _start(edition, name, "sizes_off", False)
    try:
        got, want = _steps_of_changing_size(fast, vr, name), _steps_of_changing_size(plain, vr, name)
    finally:
        fast.freeInstance()
        plain.freeInstance()
    assert _as_bits(got) == _as_bits(want)


def _counted_python_steps(edition, name, native: bool, sizes) -> int:
    """How many of the steps of ``sizes`` entered the adapter's Python (its ``do_step``, wrapped with a counter
    in the FMUs' own packages imported in this process)."""
    s, vr = _start(edition, name, f"counted_{name}_{native}", native)
    try:
        classes = [getattr(m, name) for n, m in list(sys.modules.items())
                   if n.startswith("hydroservo_") and n.endswith(f".adapters.{name}")]
        assert classes, f"the package of {name}.fmu is not imported in this process"
        seen = []
        originals = [(cls, cls.do_step) for cls in classes]
        for cls, original in originals:
            cls.do_step = lambda self, t, h, original=original: seen.append(t) or original(self, t, h)
        try:
            t = 0.0
            for h in sizes:
                s.doStep(currentCommunicationPoint=t, communicationStepSize=h)
                t += h
        finally:
            for cls, original in originals:
                cls.do_step = original
        return len(seen)
    finally:
        s.freeInstance()


@pytest.mark.parametrize("name", NATIVE_FMUS)
def test_the_native_step_is_the_path_a_step_takes(edition, name):
    """The comparisons above would pass with the native step never taken: of ten steps of one size only the
    first enters Python (it writes the native memory), and each new size once more for the valve (its
    discretisation is made in Python, then kept for every valve of that spool in the process); with
    HYDROSERVO_NATIVE_STEP=0 every step does."""
    same = [STEP] * 10                  # 1 ms: within the controllers' first sample period
    assert _counted_python_steps(edition, name, True, same) == 1
    assert _counted_python_steps(edition, name, False, same) == 10
    # a size no valve of this process has stepped with (the valves of one spool share their discretisations)
    odd = STEP * (0.7310345 + 0.01 * edition.fmi)
    two = [STEP, odd] * 5
    assert _counted_python_steps(edition, name, True, two) == (2 if name == "ProportionalValve" else 1)
    assert _counted_python_steps(edition, name, True, two) == 1        # now known: the first step primes both


def test_a_step_the_native_step_declines_is_refused_by_python_with_its_message(edition):
    """A negative load mass reaches the cylinder between native steps: the native step declines, the adapter's
    Python takes the step and refuses it with its own message, as without the native step."""
    for native in (True, False):
        messages = []
        s, vr = _start(edition, "Cylinder", f"declined_{native}", native, messages)
        try:
            c = calls(s)
            for k in range(3):
                s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            c.set([vr["m_load"]], [-1.0])
            with pytest.raises(Exception, match="rror"):          # FMPy: fmi2Error / fmi3Error
                s.doStep(currentCommunicationPoint=3 * STEP, communicationStepSize=STEP)
            text = " ".join(m for _, m in messages)
            assert "m_load = -1.0 kg must be >= 0 kg" in text, text
        finally:
            s.freeInstance()


def test_fmi3_clock_and_a_parameter_read_after_native_steps_are_current(fmu_dir):
    """After native steps a get that goes to Python (FMI 3.0's independent variable ``time``, a parameter)
    first brings the adapter up to date: the clock is the last step's end."""
    from types import SimpleNamespace

    edition = SimpleNamespace(dir=fmu_dir / "fmi3", fmi=3)
    s, vr = _start(edition, "Cylinder", "clock", True)
    try:
        for k in range(7):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        t, = s.getFloat64([vr["time"]])
        assert t == 6 * STEP + STEP
        out = s.getFloat64([vr["p_A"]])
        state = s.getFMUState()             # taken after the pull: restoring it gives the same outputs
        s.doStep(currentCommunicationPoint=7 * STEP, communicationStepSize=STEP)
        s.setFMUState(state)
        assert s.getFloat64([vr["p_A"]]) == out
        assert s.getFloat64([vr["time"]]) == [t]
        s.freeFMUState(state)
    finally:
        s.freeInstance()


def test_a_pooled_instance_steps_natively_again_from_its_own_state(edition):
    """A freed instance is kept by the guard and handed out, reset, to the next instantiation: its native
    memory is the new Python object's, and two runs in turn give the same outputs as the first."""
    runs = []
    for _ in range(3):
        s, vr = _start(edition, "ProportionalValve", "pooled", True)
        try:
            c = calls(s)
            for k in range(20):
                c.set([vr["v_i"]], [2.0 + 0.1 * k])
                s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            runs.append(_as_bits([("out", list(c.get([vr["x_s"], vr["Q_A"], vr["t_Q"]])))]))
        finally:
            s.freeInstance()
    assert runs[0] == runs[1] == runs[2]


# --- the adapter's side, in this process: the source tree's adapters with the kernels compiled here -----------
@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    build_fmus = pytest.importorskip("build_fmus")
    if build_fmus.find_compiler() is None:
        pytest.skip("no C compiler")
    from components.adapters.kernels import library

    return library(str(build_fmus.compile_kernels(tmp_path_factory.mktemp("native") / "kernels.so")))


def test_the_memory_layout_is_the_same_in_python_and_c():
    import re
    from pathlib import Path

    from components.adapters import base

    native = Path(base.__file__).parents[1] / "native"
    kernels, guard = (native / "kernels.c").read_text(), (native / "guard_common.h").read_text()
    names = re.search(r"enum \{ (NM_READY, NM_TIME[^}]*)\};", kernels).group(1).replace(" ", "").split(",")
    assert names[-1] == f"NM_HEADER={base.NM_HEADER}"
    assert {n: k for k, n in enumerate(names[:-1]) if n != "NM_SPARE"} == dict(
        NM_READY=base.NM_READY, NM_TIME=base.NM_TIME, NM_GATHER=base.NM_GATHER, NM_SCATTER=base.NM_SCATTER,
        NM_BODY=base.NM_BODY)
    assert "enum { NM_READY = 0 };" in guard and base.NM_READY == 0


def _linked(name, lib, monkeypatch):
    """A source-tree adapter ``name`` linked to a block of this process as the guard links it, kernels on."""
    import ctypes
    import importlib

    from components.adapters import base, kernels

    monkeypatch.setattr(kernels, "library", lambda path=None: lib)
    cls = getattr(importlib.import_module(f"components.adapters.{name}"), name)
    s = cls(instance_name=name, resources=None)
    s.guarded = True
    n = len(s.vars)
    block = (ctypes.c_double * (n + base.XW_WORDS))()
    for k, v in INPUTS[name].items():
        setattr(s, k, v)
    s.set_real([base.LINK_VR, base.LINK_VR + 1], [float(ctypes.addressof(block)), float(n)])
    assert block[n + base.XW_ACK] == n and block[n + base.XW_NATIVE_MEM] == ctypes.addressof(s._nmem)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    vr = {v.name: k for k, v in s.vars.items()}
    for k in INPUTS[name]:
        block[vr[k]] = getattr(s, k)
    return s, block, vr, n


@pytest.mark.parametrize("name", NATIVE_FMUS)
def test_native_steps_then_a_pull_give_the_python_steps_floats(lib, monkeypatch, name):
    """Two adapters of ``name``: one steps in Python throughout, the other once in Python (which writes the
    native memory) and then by its native step, called here as the guard calls it; every output after every
    step, and after a pull the adapter's own attributes (outputs, clock, state), equal to the bit."""
    import ctypes
    import random
    import struct

    from components.adapters import base

    fn_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_double)
    py, py_block, vr, n = _linked(name, lib, monkeypatch)
    nat, nat_block, _, _ = _linked(name, lib, monkeypatch)
    native = fn_type(int(nat_block[n + base.XW_NATIVE_FN]))
    outs = [vr[v.name] for v in py.OUTPUTS]
    rng = random.Random(zlib.crc32(name.encode()))
    t, h = 0.0, STEP
    taken, stale = 0, False
    for step in range(60):
        for k in rng.sample(list(INPUTS[name]), k=min(2, len(INPUTS[name]))):
            value = INPUTS[name][k] * rng.uniform(0.7, 1.3)
            py_block[vr[k]] = nat_block[vr[k]] = value
            py_block[n + base.XW_PENDING] = nat_block[n + base.XW_PENDING] = 1.0
        py.do_step(t, h)
        if nat._nmem[base.NM_READY] == 1.0 and native(ctypes.addressof(nat._nmem), ctypes.addressof(nat_block), t, h) == 0:
            taken, stale = taken + 1, True
        else:                                   # as the guard: a pull after native steps, then Python's step
            if stale:
                assert base._native_pull(nat) == 0
            nat.do_step(t, h)
            stale = False
        t += h
        got = struct.pack(f"{len(outs)}d", *(nat_block[r] for r in outs))
        assert got == struct.pack(f"{len(outs)}d", *(py_block[r] for r in outs)), f"step {step}"
    # every step after the first, but a sampled controller's steps with a sample due (60 steps of 0.1 ms:
    # the PID's 1 ms samples at 1..5 ms, the state feedback's 5 ms sample at 5 ms)
    assert taken == {"PIDController": 54, "StateFeedbackController": 58}.get(name, 59)
    assert base._native_pull(nat) == 0
    assert nat.fmu_time == py.fmu_time
    assert [getattr(nat, v.name) for v in py.OUTPUTS] == [getattr(py, v.name) for v in py.OUTPUTS]
    assert nat.internal_state() == py.internal_state()


# --- every shipped scenario, with and without the native step --------------------------------------------------
_SCENARIO_SCRIPT = r"""
import pickle, sys
from pathlib import Path
from scenarios.catalogue import resolve_scenario, scenario_names
from scenarios.run import simulate
out = {}
for name in scenario_names():
    resolved = resolve_scenario(name, {})
    e = resolved.experiment
    stop = min(e.stop_time, e.start_time + 400 * e.step_size)      # 400 plant steps of each
    r = simulate(resolve_scenario(name, {"stop_time": stop}), Path(sys.argv[1]))
    assert not r.error, (name, r.error)
    out[name] = r.signals.tobytes()
sys.stdout.buffer.write(pickle.dumps(out))
"""


def test_every_scenario_gives_the_same_floats_with_and_without_the_native_step(fmu_dir, tmp_path):
    """Every scenario of the catalogue, 400 plant steps each, in a fresh process with the native step and in one
    with ``HYDROSERVO_NATIVE_STEP=0``: every recorded value equal to the bit (the cylinder's exponential
    included: both paths run the same kernel; the Python forms are compared in tests/physics/kernels_test.py)."""
    import pickle
    import subprocess

    runs = {}
    for native in ("1", "0"):
        env = dict(os.environ, HYDROSERVO_NATIVE_STEP=native)
        p = subprocess.run([sys.executable, "-c", _SCENARIO_SCRIPT, str(fmu_dir)], env=env, capture_output=True,
                           timeout=600)
        assert p.returncode == 0, p.stderr.decode()[-3000:]
        runs[native] = p.stdout
    on, off = (pickle.loads(runs[k]) for k in ("1", "0"))
    assert on.keys() == off.keys() and len(on) >= 10
    differ = [name for name in on if on[name] != off[name]]
    assert not differ, differ


def _failing_pulls(name: str, exc: type[BaseException]):
    """Every ``name`` adapter class of the FMUs' packages in this process made to raise ``exc`` when a pull
    takes its state (``native_take``); undone by calling what is returned."""
    classes = [getattr(m, name) for n, m in list(sys.modules.items())
               if n.startswith("hydroservo_") and n.endswith(f".adapters.{name}")]
    assert classes
    originals = [(cls, cls.__dict__.get("native_take")) for cls in classes]

    def broken(self, mem, body):
        raise exc("a pull that fails")

    for cls, _ in originals:
        cls.native_take = broken

    def undo():
        for cls, original in originals:
            if original is None:
                del cls.native_take
            else:
                cls.native_take = original
    return undo


def test_a_failed_pull_says_why_and_a_state_restore_still_works(edition):
    """A pull that fails (here a KeyboardInterrupt raised while the adapter takes its state): the call that needed
    it fails with the exception named in the host's messages (the master reads an interrupt there); a state
    restore, which replaces everything a pull brings, still succeeds at the first try, and the steps after it
    are those of a run that never failed."""
    messages = []
    s, vr = _start(edition, "Cylinder", "failing_pull", True, messages)
    c = calls(s)
    try:
        for k in range(3):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        state = c.get_state()
        for k in range(3, 6):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        undo = _failing_pulls("Cylinder", KeyboardInterrupt)
        try:
            with pytest.raises(Exception, match="rror"):
                c.get([vr["stroke"]])                   # a parameter: forwarded to Python, after a pull
            text = " ".join(m for _, m in messages)
            assert "KeyboardInterrupt: a pull that fails" in text and "could not be brought up to date" in text
        finally:
            undo()
        c.set_state(state)                              # restored: the instance goes on
        after = []
        for k in range(3, 9):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            after.append(c.get([vr["p_A"], vr["y"]]))
        # a second state restore after native steps, its pull failing: the restore succeeds, with a warning
        for k in range(9, 12):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        undo = _failing_pulls("Cylinder", RuntimeError)
        try:
            c.set_state(state)
        finally:
            undo()
        again = []
        for k in range(3, 9):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            again.append(c.get([vr["p_A"], vr["y"]]))
        c.free_state(state)
    finally:
        s.freeInstance()
    clean, vr2 = _start(edition, "Cylinder", "clean_pull", True)
    try:
        want = []
        for k in range(9):
            clean.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
            if k >= 3:
                want.append(calls(clean).get([vr2["p_A"], vr2["y"]]))
    finally:
        clean.freeInstance()
    assert after == want and again == want


@pytest.mark.parametrize("params", [
    dict(kind=0.0, value=2.5),
    dict(kind=1.0, initial=-1.0, final=3.0, time=0.0012),
    dict(kind=2.0, initial=0.5, start=0.001, stop=0.004, rate=250.0),
    dict(kind=3.0, offset=0.2, amplitude=1.5, frequency=90.0, start=0.0015, phase=0.3),
    dict(kind=4.0, amplitude=2.0, frequency=0.0, time=0.002),
    dict(kind=4.0, amplitude=2.0, frequency=70.0, time=0.002),
], ids=["constant", "step", "ramp", "sine", "step_or_sine-step", "step_or_sine-sine"])
def test_every_signal_kind_steps_natively_as_in_python(lib, monkeypatch, params):
    """The source's compiled step for each signal kind, switching instants and the ramp's ends inside the run,
    against its Python step: the value and the rate after every step equal to the bit."""
    import ctypes
    import struct

    from components.adapters import base

    def linked():
        s, block, vr, n = _linked("SignalSource", lib, monkeypatch)
        s.enter_initialization_mode()           # the parameters, then the initialisation again
        for k, v in params.items():
            setattr(s, k, v)
        s.exit_initialization_mode()
        return s, block, vr, n

    py, py_block, vr, n = linked()
    nat, nat_block, _, _ = linked()
    fn_type = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_double)
    native = fn_type(int(nat_block[n + base.XW_NATIVE_FN]))
    outs = [vr["y"], vr["dy_dt"]]
    t, taken, values = 0.0, 0, []
    for step in range(60):
        py.do_step(t, STEP)
        if nat._nmem[base.NM_READY] == 1.0 and native(ctypes.addressof(nat._nmem), ctypes.addressof(nat_block),
                                                     t, STEP) == 0:
            taken += 1
        else:
            nat.do_step(t, STEP)
        t += STEP
        assert struct.pack("2d", *(nat_block[r] for r in outs)) == struct.pack("2d", *(py_block[r] for r in outs)), \
            f"step {step}"
        values.append(nat_block[vr["y"]])
    assert taken == 59
    # the parameters took: the constant is its value, every other kind moves within the run
    assert values[-1] == 2.5 if params["kind"] == 0.0 else len(set(values)) >= 2
