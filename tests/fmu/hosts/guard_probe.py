"""Host script for tests/fmu/guard_test.py: drives one FMU through fmpy's low-level classes in this (fresh)
process and prints one JSON line of what happened.  A crash of the process is the test's failure.

    python guard_probe.py CASE FMU [ARG]
"""
import ctypes
import json
import math
import sys

import fmpy
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, fmi2CallbackAllocateMemoryTYPE, \
    fmi2CallbackFreeMemoryTYPE, fmi2FMUstate
from fmpy.fmi3 import FMU3Slave

MESSAGES: list[str] = []


def status(call) -> int:
    try:
        call()
        return 0
    except FMICallException as exc:
        return int(exc.status)


def open_slave(path: str, name: str = "probe"):
    md = read_model_description(path)
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=name)
    return s, md, {v.name: v.valueReference for v in md.modelVariables}


def fmi2_callbacks():
    """An FMI 2.0 logger that expands the message as the printf format it is (as a C host does)."""
    libc = ctypes.CDLL(None)

    def logger(env, name, status, category, message):
        buf = ctypes.create_string_buffer(65536)
        libc.snprintf(buf, ctypes.c_size_t(65536), message)   # the message is the format, no arguments
        MESSAGES.append(buf.value.decode("utf-8", "replace"))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(lambda n, size: libc.calloc(n, size))
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(lambda p: libc.free(p))
    cb._keep = logger   # noqa: SLF001 (keep the Python callable alive)
    return cb


def case_format(path: str, name: str) -> dict:
    """An instance name with printf directives, and an error message that quotes it."""
    s, md, vr = open_slave(path, name)
    s.instantiate(callbacks=fmi2_callbacks())
    s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    s.setReal([vr["Q_A"]], [math.nan])
    step = status(lambda: s.doStep(0.0, 1e-4))
    s.freeInstance()
    return dict(step=step, messages=MESSAGES)


def case_fmi2_states(path: str, _arg: str) -> dict:
    """FMI 2.0 state memory contract: a freed state's pointer is NULL, a second free is harmless, getting into
    an existing state updates it in place, foreign/garbage states are refused and the instance goes on."""
    import resource

    s, md, vr = open_slave(path)
    s.instantiate(); s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.exitInitializationMode()
    state = s.getFMUState()
    first = state.value
    s.freeFMUState(state)
    out = dict(null_after_free=state.value is None)
    out["second_free"] = status(lambda: s.freeFMUState(state))
    st = fmi2FMUstate()
    s.fmi2GetFMUstate(s.component, ctypes.byref(st))
    same = st.value
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for _ in range(3000):
        s.fmi2GetFMUstate(s.component, ctypes.byref(st))
    out["kb_per_get_into_existing"] = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 3000
    out["updated_in_place"] = st.value == same and first is not None
    bogus = ctypes.create_string_buffer(64)                  # a pointer the FMU never handed out
    out["bogus_set"] = status(lambda: s.fmi2SetFMUstate(s.component, fmi2FMUstate(ctypes.addressof(bogus))))
    out["bogus_free"] = status(lambda: s.fmi2FreeFMUstate(s.component, ctypes.byref(fmi2FMUstate(ctypes.addressof(bogus)))))
    garbage = (ctypes.c_char * 64)(*b"not a state at all, just some bytes of the right length ....")
    dst = fmi2FMUstate()
    out["garbage_deserialize"] = status(lambda: s.fmi2DeSerializeFMUstate(s.component, garbage, 64, ctypes.byref(dst)))
    size = ctypes.c_size_t()
    s.fmi2SerializedFMUstateSize(s.component, st, ctypes.byref(size))
    short = (ctypes.c_char * 8)()
    out["short_buffer"] = status(lambda: s.fmi2SerializeFMUstate(s.component, st, short, 8))
    s.setReal([vr["u"]], [1.0]); s.doStep(0.0, 1e-3)
    out["goes_on"] = s.getReal([vr["x_v"]])[0] > 0
    s.freeFMUState(st)
    s.terminate(); s.freeInstance()
    return out


def case_unsupported(path: str, _arg: str) -> dict:
    """Every call a co-simulation instance does not support (and illegal calls) answers Error and leaves the
    instance as it was: the run after them equals a fresh run."""
    def run(with_calls: bool) -> tuple[list, list]:
        s, md, vr = open_slave(path, "u" if with_calls else "fresh")
        fmi3 = md.fmiVersion.startswith("3")
        got = []
        s.instantiate()
        if with_calls:
            got.append(status(lambda: s.doStep(0.0, 1e-3)))           # not allowed before initialisation
        if fmi3:
            s.enterInitializationMode(startTime=0.0)
        else:
            s.setupExperiment(startTime=0.0); s.enterInitializationMode()
        s.exitInitializationMode()
        d = (ctypes.c_double * 4)()
        vrs = (ctypes.c_uint * 1)(vr["x_v"])
        if with_calls and fmi3:
            b = ctypes.c_bool()
            calls = [lambda: s.fmi3GetContinuousStateDerivatives(s.component, d, 4),
                     lambda: s.fmi3GetContinuousStates(s.component, d, 3),
                     lambda: s.fmi3GetNominalsOfContinuousStates(s.component, d, 1),
                     lambda: s.fmi3GetEventIndicators(s.component, d, 2),
                     lambda: s.fmi3SetContinuousStates(s.component, d, 2),
                     lambda: s.fmi3SetTime(s.component, 0.5),
                     lambda: s.fmi3EnterContinuousTimeMode(s.component),
                     lambda: s.fmi3EnterEventMode(s.component),
                     lambda: s.fmi3EnterStepMode(s.component),
                     lambda: s.fmi3GetDirectionalDerivative(s.component, vrs, 1, vrs, 1, d, 1, d, 1),
                     lambda: s.fmi3GetOutputDerivatives(s.component, vrs, 1, (ctypes.c_int * 1)(1), d, 1),
                     lambda: s.fmi3UpdateDiscreteStates(s.component, ctypes.byref(b), ctypes.byref(b),
                                                        ctypes.byref(b), ctypes.byref(b), ctypes.byref(b),
                                                        ctypes.byref(ctypes.c_double())),
                     lambda: s.fmi3GetInt32(s.component, vrs, 1, (ctypes.c_int * 1)(), 1),
                     lambda: s.fmi3GetBoolean(s.component, vrs, 1, (ctypes.c_bool * 1)(), 1),
                     lambda: s.fmi3GetString(s.component, vrs, 1, (ctypes.c_char_p * 1)(), 1),
                     lambda: s.fmi3GetFloat64(s.component, (ctypes.c_uint * 1)(99999), 1, d, 1),
                     lambda: s.fmi3GetFloat64(s.component, vrs, 1, d, 3),
                     lambda: s.fmi3SetFloat64(s.component, (ctypes.c_uint * 1)(0), 1, d, 1),     # time
                     lambda: s.fmi3EnterInitializationMode(s.component, False, 0.0, 0.0, False, 0.0)]
            got += [status(c) for c in calls]
        elif with_calls:
            calls = [lambda: s.fmi2GetDirectionalDerivative(s.component, vrs, 1, vrs, 1, d, d),
                     lambda: s.fmi2GetRealOutputDerivatives(s.component, vrs, 1, (ctypes.c_int * 1)(1), d),
                     lambda: s.fmi2SetRealInputDerivatives(s.component, vrs, 1, (ctypes.c_int * 1)(1), d),
                     lambda: s.fmi2CancelStep(s.component),
                     lambda: s.fmi2GetInteger(s.component, vrs, 1, (ctypes.c_int * 1)()),
                     lambda: s.fmi2GetBoolean(s.component, vrs, 1, (ctypes.c_int * 1)()),
                     lambda: s.fmi2GetString(s.component, vrs, 1, (ctypes.c_char_p * 1)()),
                     lambda: s.fmi2GetReal(s.component, (ctypes.c_uint * 1)(99999), 1, d),
                     lambda: s.fmi2SetReal(s.component, (ctypes.c_uint * 1)(vr["time_constant"]), 1, d),
                     lambda: s.fmi2SetupExperiment(s.component, False, 0.0, 0.0, False, 0.0),
                     lambda: s.fmi2EnterInitializationMode(s.component)]
            got += [status(c) for c in calls]
        get, set_ = (s.getFloat64, s.setFloat64) if fmi3 else (s.getReal, s.setReal)
        rows = []
        for n in range(20):
            set_([vr["u"]], [math.sin(n / 3.0)])
            s.doStep(n * 1e-3, 1e-3)
            rows.append(get([vr["x_v"], vr["Q_L"]]))
        s.terminate(); s.freeInstance()
        return got, rows

    statuses, rows = run(True)
    _, fresh = run(False)
    return dict(statuses=statuses, equal=rows == fresh)


def case_host_mishaps(path: str, _arg: str) -> dict:
    """What a careless host does: free an instance twice, a logger that calls back into the FMU, a first
    instantiation refused and its folder deleted before the FMU is extracted anew.  None may hang or crash."""
    import os
    import shutil

    md = read_model_description(path)
    fmi3 = md.fmiVersion.startswith("3")
    out = {}
    s, _, vr = open_slave(path, "twice")
    s.instantiate()
    c = s.component
    free = s.fmi3FreeInstance if fmi3 else s.fmi2FreeInstance
    free(c); free(c)                        # the second is ignored (it used to link the pool into a loop)
    s2, _, _ = open_slave(path, "after")
    s2.instantiate(); s2.freeInstance()
    out["double_free"] = "survived"
    # a logger that reads a value when it is told of an error: refused inside the callback, no recursion
    calls = []
    s3, _, vr3 = open_slave(path, "reentrant")

    def logger(*args):
        calls.append(status(lambda: s3.getFloat64([vr3["x_v"]]) if fmi3 else s3.getReal([vr3["x_v"]])))

    if fmi3:
        s3.instantiate(logMessage=logger)
        s3.enterInitializationMode(startTime=0.0); s3.exitInitializationMode()
        s3.setFloat64([vr3["u"]], [math.nan])
    else:
        from fmpy.fmi2 import fmi2CallbackLoggerTYPE
        cb = fmi2_callbacks()
        cb.logger = fmi2CallbackLoggerTYPE(lambda *a: logger())
        s3.instantiate(callbacks=cb)
        s3.setupExperiment(startTime=0.0); s3.enterInitializationMode(); s3.exitInitializationMode()
        s3.setReal([vr3["u"]], [math.nan])
    out["step_with_reentrant_logger"] = status(lambda: s3.doStep(0.0, 1e-4))
    out["nested_calls"] = sorted(set(calls))
    out["read_after"] = status(lambda: s3.getFloat64([vr3["x_v"]]) if fmi3 else s3.getReal([vr3["x_v"]]))
    # a refused first instantiation, its folder deleted, the FMU extracted anew (a new build's core must
    # still find pythonfmu's library)
    s4, _, _ = open_slave(path, "first")
    s4.instanceName = ""
    try:
        s4.instantiate()
        out["empty_name"] = 0
    except Exception:   # FMPy raises a plain Exception when fmi2Instantiate returns NULL
        out["empty_name"] = "refused"
    shutil.rmtree(s4.unzipDirectory)
    s5, _, _ = open_slave(path, "second")
    out["after_folder_gone"] = status(s5.instantiate)
    s5.freeInstance()
    out["pid"] = os.getpid()
    return out


def case_global(path: str, names: str) -> dict:
    """A host that loads several FMUs with RTLD_GLOBAL (as JNA-based hosts do): each guard keeps its own
    functions and data (it used to take another guard's anchor and call itself for ever)."""
    import os

    base = os.path.dirname(path)
    done = []
    for name in names.split(","):
        p = os.path.join(base, f"{name}.fmu")
        md = read_model_description(p)
        d = fmpy.extract(p)
        plat = "x86_64-linux" if md.fmiVersion.startswith("3") else "linux64"
        ctypes.CDLL(f"{d}/binaries/{plat}/{md.coSimulation.modelIdentifier}.so", mode=os.RTLD_GLOBAL)
        cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
        s = cls(guid=md.guid, unzipDirectory=d, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        s.instantiate()
        done.append(name)
    return dict(instantiated=done)


CASES = dict(format=case_format, fmi2_states=case_fmi2_states, unsupported=case_unsupported,
             host_mishaps=case_host_mishaps, global_=case_global)

if __name__ == "__main__":
    print(json.dumps(CASES[sys.argv[1]](sys.argv[2], sys.argv[3] if len(sys.argv) > 3 else "")))
    sys.exit(0)
