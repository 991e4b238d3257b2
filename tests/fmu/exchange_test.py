"""The guard's exchange block (components/native/guard_common.h, "the exchange block") against the plain calls.

In step mode the guard keeps the inputs a host sets in a block shared with the adapter and answers gets of
inputs and outputs from it; the adapter takes pending inputs at its next step and writes its outputs there.
Every other call into Python first forwards the pending inputs.  Here two instances of each FMU in one process
play the same seeded sequence -- input changes, steps, reads of outputs, inputs and parameters, FMU states
taken and restored between a set and a step, resets, terminate -- one with the block (the default) and one
with ``HYDROSERVO_EXCHANGE=0`` (every value through a call into Python, the code before the block); every read
must be equal to the bit.
"""
from __future__ import annotations

import os
import random
import struct
import zlib

import pytest

from tests.fmu.fmu_inputs import INPUTS
from tests.fmu.slaves import calls, enter_initialization, instantiate, open_slave

FMUS_WITH_INPUTS = [name for name, inputs in INPUTS.items() if inputs]
STEP = 1e-4


def _start(edition, name, instance, exchange: bool, direct: bool = True):
    os.environ["HYDROSERVO_EXCHANGE"] = "1" if exchange else "0"     # read by the guard at instantiation
    os.environ["HYDROSERVO_DIRECT_STEP"] = "1" if direct else "0"
    try:
        s, vr = open_slave(edition.dir, name, instance)
        instantiate(s)
    finally:
        os.environ.pop("HYDROSERVO_EXCHANGE", None)
        os.environ.pop("HYDROSERVO_DIRECT_STEP", None)
    enter_initialization(s)
    s.exitInitializationMode()
    return s, vr


def _script(seed: int, n_ops: int) -> list[tuple]:
    rng = random.Random(seed)
    ops = []
    for _ in range(n_ops):
        ops.append(rng.choices(["step", "inputs", "read", "read_inputs", "read_param", "get_state", "set_state",
                                "reset", "steps", "status"], weights=[6, 5, 4, 1, 0.5, 1, 1, 0.3, 1, 0.5])[0])
    return [(op, rng.random()) for op in ops]


def _play(s, vr, name, script) -> list:
    c = calls(s)
    md_inputs = INPUTS[name]
    in_vrs = [vr[k] for k in md_inputs]
    outs = [vr[n] for n in sorted(_outputs(s))]
    params = _params(s)
    t, reads, state = 0.0, [], None

    def init():
        enter_initialization(s)
        s.exitInitializationMode()

    fmi3 = hasattr(s, "enterStepMode")
    for op, x in script:
        if op == "step":
            done = s.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
            if fmi3:                # (eventHandlingNeeded, terminateSimulation, earlyReturn, lastSuccessfulTime)
                reads.append(("step", list(done)))
            t += STEP
        elif op == "status" and not fmi3:
            from fmpy.fmi2 import fmi2LastSuccessfulTime

            reads.append(("last", [s.getRealStatus(fmi2LastSuccessfulTime)]))
        elif op == "steps":
            for _ in range(5):
                s.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
                t += STEP
        elif op == "inputs":      # some inputs, scaled (a value set twice is no change)
            k = max(1, int(x * len(in_vrs)) + 1)
            c.set(in_vrs[:k], [v * (0.5 + x) for v in list(md_inputs.values())[:k]])
        elif op == "read":
            reads.append(("out", list(c.get(outs))))
        elif op == "read_inputs":
            reads.append(("in", list(c.get(in_vrs))))
        elif op == "read_param" and params:
            reads.append(("par", list(c.get(params[:2] + outs[:1]))))
        elif op == "get_state":
            if state is not None:
                c.free_state(state[0])
            state = (c.get_state(), t)
        elif op == "set_state" and state is not None:
            c.set_state(state[0])
            t = state[1]
        elif op == "reset":
            if state is not None:
                c.free_state(state[0])
                state = None
            s.reset()
            init()
            t = 0.0
    reads.append(("out", list(c.get(outs))))
    if not fmi3:
        from fmpy.fmi2 import fmi2LastSuccessfulTime

        s.doStep(currentCommunicationPoint=t, communicationStepSize=STEP)
        reads.append(("last", [s.getRealStatus(fmi2LastSuccessfulTime)]))
    s.terminate()
    reads.append(("after_terminate", list(c.get(in_vrs + outs))))
    return reads


def _as_bits(reads):
    """Reads with each value as its 8 bytes (a NaN equals itself)."""
    return [(k, [struct.pack("d", float(v)) for v in values]) for k, values in reads]


def _outputs(s):
    from fmpy import read_model_description

    md = read_model_description(s.unzipDirectory)
    return {v.name for v in md.modelVariables if v.causality == "output"}


def _params(s):
    from fmpy import read_model_description

    md = read_model_description(s.unzipDirectory)
    return [v.valueReference for v in md.modelVariables if v.causality == "parameter"]


@pytest.mark.parametrize("name", FMUS_WITH_INPUTS)
def test_the_direct_step_reads_what_pythonfmus_step_reads(edition, name):
    """The guard's direct step (guard_common.h) against pythonfmu(3)'s doStep, the block on in both: every
    read, FMI 2.0's fmi2LastSuccessfulTime and FMI 3.0's doStep results included, equal to the bit."""
    script = _script(zlib.crc32(name.encode()) + 7 * edition.fmi, 160)
    fast, vr = _start(edition, name, "direct_on", True, True)
    plain, _ = _start(edition, name, "direct_off", True, False)
    try:
        got = _play(fast, vr, name, script)
        os.environ["HYDROSERVO_DIRECT_STEP"] = "0"       # the guard reads it again at the link after a reset
        try:
            want = _play(plain, vr, name, script)
        finally:
            os.environ.pop("HYDROSERVO_DIRECT_STEP", None)
    finally:
        fast.freeInstance()
        plain.freeInstance()
    assert _as_bits(got) == _as_bits(want)
    assert sum(kind in ("last", "step") for kind, _ in got) >= 2


@pytest.mark.parametrize("name", FMUS_WITH_INPUTS)
def test_the_exchange_block_reads_what_the_plain_calls_read(edition, name):
    script = _script(zlib.crc32(name.encode()) + edition.fmi, 160)
    fast, vr = _start(edition, name, "exchange_on", True)
    plain, _ = _start(edition, name, "exchange_off", False)
    try:
        got, want = _play(fast, vr, name, script), _play(plain, vr, name, script)
    finally:
        fast.freeInstance()
        plain.freeInstance()
    assert_same_reads(got, want, name, edition)


def assert_same_reads(got, want, name, edition) -> None:
    """Two plays' reads equal to the bit, the first that differs named; enough output reads to mean something."""
    assert len(got) == len(want)
    got, want = _as_bits(got), _as_bits(want)
    for k, (g, w) in enumerate(zip(got, want)):
        assert g == w, f"{name} FMI {edition.fmi}.0: read {k} ({g[0]}) differs: {g[1][:4]} vs {w[1][:4]}"
    assert sum(kind == "out" for kind, _ in got) > 20


def test_the_adapter_side_of_the_block_matches_the_guard_and_takes_and_writes_values():
    """The comparison above would also pass with the block never linked (both instances forwarding every call):
    here the adapter's constants are the guard's (guard_common.h), and an adapter linked to a block of this
    process takes pending inputs at its step and writes its outputs and the fresh mark there."""
    import ctypes
    import re
    from pathlib import Path

    from components.adapters import base
    from components.adapters.RotationalLoad import RotationalLoad

    header = (Path(base.__file__).parents[1] / "native" / "guard_common.h").read_text()
    assert int(re.search(r"#define HS_LINK_VR (\d+)u", header).group(1)) == base.LINK_VR
    words = dict(re.findall(r"(XW_\w+) = (\d+)", header))
    assert {k: int(v) for k, v in words.items()} == dict(XW_PENDING=base.XW_PENDING, XW_FRESH=base.XW_FRESH,
                                                         XW_ACK=base.XW_ACK, XW_STEP_FN=base.XW_STEP_FN,
                                                         XW_SELF=base.XW_SELF, XW_NATIVE_FN=base.XW_NATIVE_FN,
                                                         XW_NATIVE_MEM=base.XW_NATIVE_MEM, XW_PULL_FN=base.XW_PULL_FN,
                                                         XW_WORDS=base.XW_WORDS)
    assert int(re.search(r"#define HS_DIRECT_FLUSH (\d+)", header).group(1)) == base.DIRECT_FLUSH
    s = RotationalLoad(instance_name="x", resources=None)
    s.guarded = True                         # as inside a guarded FMU (the source tree has no guard)
    n = len(s.vars)
    block = (ctypes.c_double * (n + base.XW_WORDS))()
    s.set_real([base.LINK_VR, base.LINK_VR + 1], [float(ctypes.addressof(block)), float(n)])
    assert block[n + base.XW_ACK] == n
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    vr = {v.name: k for k, v in s.vars.items()}
    assert block[n + base.XW_FRESH] == 1.0 and block[vr["T_L"]] == s.T_L
    block[vr["omega"]], block[n + base.XW_PENDING] = 12.5, 1.0         # as the guard keeps a host's set
    block[n + base.XW_FRESH] = 0.0
    s.do_step(0.0, 1e-4)
    assert s.omega == 12.5 and block[n + base.XW_PENDING] == 0.0
    assert block[n + base.XW_FRESH] == 1.0
    assert [block[vr[v.name]] for v in s.OUTPUTS] == [getattr(s, v.name) for v in s.OUTPUTS]
    assert s.omega_lin == 12.5 and block[vr["omega_lin"]] == 12.5


def test_the_adapter_side_of_the_direct_step():
    """What a link hands the guard for the direct step (the step function and the instance), and what
    ``_direct_step`` returns: the status, plus DIRECT_FLUSH when the step left log messages; an exception in
    the step is logged with its traceback and fails the step."""
    import ctypes

    from components.adapters import base
    from components.adapters.RotationalLoad import RotationalLoad

    s = RotationalLoad(instance_name="x", resources=None)
    s.guarded = True
    n = len(s.vars)
    block = (ctypes.c_double * (n + base.XW_WORDS))()
    s.set_real([base.LINK_VR, base.LINK_VR + 1], [float(ctypes.addressof(block)), float(n)])
    assert block[n + base.XW_STEP_FN] == id(base._direct_step) and block[n + base.XW_SELF] == id(s)
    s.enter_initialization_mode()
    s.exit_initialization_mode()
    s.log_queue.clear()
    assert base._direct_step(s, 0.0, 1e-4) == 0 and s.fmu_time == 1e-4
    s.log("a message")
    assert base._direct_step(s, 1e-4, 1e-4) == base.DIRECT_FLUSH
    s.log_queue.clear()

    def broken(t, h):
        raise RuntimeError("no physics today")

    s.do_step = broken
    assert base._direct_step(s, 2e-4, 1e-4) == 3 + base.DIRECT_FLUSH
    assert "RuntimeError: no physics today" in s.log_queue[-1].msg and "[doStep]" in s.log_queue[-1].msg


@pytest.mark.parametrize("direct", [True, False])
def test_the_direct_step_is_the_path_a_step_takes(edition, direct):
    """The comparison above would pass with the direct step never taken: here the FMU's own ``_direct_step``
    (in the package inside the FMU) is wrapped with a counter, the guard links it again at a reset, and ten
    steps call it ten times -- or never with HYDROSERVO_DIRECT_STEP=0 (the native step off: it would take all
    steps but the first)."""
    import sys

    s, vr = _start(edition, "Servovalve", f"counted_{direct}", True, direct)
    try:
        modules = [m for n, m in sys.modules.items() if n.endswith(".adapters.base") and n.startswith("hydroservo_")
                   and hasattr(m, "_direct_step")]
        assert modules, "the FMU's package is not imported in this process"
        calls_seen = []
        originals = {m: m._direct_step for m in modules}
        for m, f in originals.items():      # the adapter keeps the function it hands over alive
            m._direct_step = lambda slave, t, h, f=f: calls_seen.append(t) or f(slave, t, h)
        if not direct:
            os.environ["HYDROSERVO_DIRECT_STEP"] = "0"
        os.environ["HYDROSERVO_NATIVE_STEP"] = "0"      # every step through Python (tests/fmu/native_test.py)
        try:
            s.reset()
            enter_initialization(s)
            s.exitInitializationMode()
        finally:
            os.environ.pop("HYDROSERVO_DIRECT_STEP", None)
            os.environ.pop("HYDROSERVO_NATIVE_STEP", None)
            for m, f in originals.items():
                m._direct_step = f
        for k in range(10):
            s.doStep(currentCommunicationPoint=k * STEP, communicationStepSize=STEP)
        assert len(calls_seen) == (10 if direct else 0)
    finally:
        s.freeInstance()
