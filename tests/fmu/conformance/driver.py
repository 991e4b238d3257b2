"""Run conformance cases against an FMU's shared library, through ctypes, in this process.

Usage: ``python driver.py CASES.json`` prints one JSON line per case (flushed at once, so that the parent
knows which case a crash interrupted); :mod:`tests.fmu.conformance.runner` starts it and checks the results.

This is a bare host: it loads ``binaries/<platform>/<id>.so`` with ctypes and calls the FMI functions itself
(own prototypes below, all pointers as ``void *``), so that it can pass what a careful host never would:
NULL, wrong lengths, out-of-range value references, zero-length arrays, odd instance names.  It checks
nothing; it reports the status of every call (``"absent"`` when the library does not export the function),
the values read and the log messages, and the parent compares them with what the standard defines.

A case (JSON object):
  ``id``, ``edition`` (2 or 3), ``dir`` (the extracted FMU), ``model`` (model identifier), ``token`` (GUID /
  instantiation token), ``vars`` ({"params": [[vr, value]...], "inputs": [[vr, value]...], "outputs": [vr...],
  "independent": vr or null}), ``state`` (instantiated | init | step | terminated | error), ``name``
  (instance name), ``ops`` (list of operations, see ``ops.OPS``), ``probe`` (bool: afterwards reset the
  instance and run :data:`PROBE_STEPS` steps; the outputs must equal a fresh process's), ``bad_param``
  ([vr, value] refused at exit from initialisation: how the error state is reached without inputs), and
  ``kind`` (call | fresh | instantiate | fuzz | replay | reload: see ``ops.run_case``).
"""
from __future__ import annotations

import ctypes
import json
import math
import os
import sys
from ctypes import (CFUNCTYPE, addressof, c_bool, c_char, c_char_p, c_double, c_int, c_size_t, c_uint, c_void_p,
                    cast)

STATUS2 = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
STATUS3 = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal"}
#: the probe: after reset, initialise with the case's parameters and inputs and take this many steps
PROBE_STEPS = 3
STEP = 1e-3

# ---- prototypes: p pointer, z size_t, d double, i int, b bool (fmi3Boolean), u uint32, s char* -----------------
_T = {"p": c_void_p, "z": c_size_t, "d": c_double, "i": c_int, "b": c_bool, "u": c_uint, "s": c_char_p}
_TYPED = ("Real", "Integer", "Boolean", "String")
FMI2 = {
    "fmi2GetTypesPlatform": "s:", "fmi2GetVersion": "s:", "fmi2SetDebugLogging": "i:pizp",
    "fmi2Instantiate": "p:sisspii", "fmi2FreeInstance": "v:p", "fmi2SetupExperiment": "i:piddid",
    "fmi2EnterInitializationMode": "i:p", "fmi2ExitInitializationMode": "i:p", "fmi2Terminate": "i:p",
    "fmi2Reset": "i:p",
    **{f"fmi2Get{t}": "i:ppzp" for t in _TYPED}, **{f"fmi2Set{t}": "i:ppzp" for t in _TYPED},
    "fmi2GetFMUstate": "i:pp", "fmi2SetFMUstate": "i:pp", "fmi2FreeFMUstate": "i:pp",
    "fmi2SerializedFMUstateSize": "i:ppp", "fmi2SerializeFMUstate": "i:pppz", "fmi2DeSerializeFMUstate": "i:ppzp",
    "fmi2GetDirectionalDerivative": "i:ppzpzpp", "fmi2SetRealInputDerivatives": "i:ppzpp",
    "fmi2GetRealOutputDerivatives": "i:ppzpp", "fmi2DoStep": "i:pddi", "fmi2CancelStep": "i:p",
    "fmi2GetStatus": "i:pip", "fmi2GetRealStatus": "i:pip", "fmi2GetIntegerStatus": "i:pip",
    "fmi2GetBooleanStatus": "i:pip", "fmi2GetStringStatus": "i:pip",
    # Model Exchange only: a co-simulation FMU need not export them; if it does, they must refuse
    "fmi2EnterEventMode": "i:p", "fmi2NewDiscreteStates": "i:pp", "fmi2EnterContinuousTimeMode": "i:p",
    "fmi2CompletedIntegratorStep": "i:pipp", "fmi2SetTime": "i:pd", "fmi2SetContinuousStates": "i:ppz",
    "fmi2GetDerivatives": "i:ppz", "fmi2GetEventIndicators": "i:ppz", "fmi2GetContinuousStates": "i:ppz",
    "fmi2GetNominalsOfContinuousStates": "i:ppz",
}
_TYPES3 = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
           "Boolean", "String")
FMI3 = {
    "fmi3GetVersion": "s:", "fmi3SetDebugLogging": "i:pbzp",
    "fmi3InstantiateModelExchange": "p:sssbbpp", "fmi3InstantiateCoSimulation": "p:sssbbbbpzppp",
    "fmi3InstantiateScheduledExecution": "p:sssbbppppp", "fmi3FreeInstance": "v:p",
    "fmi3EnterInitializationMode": "i:pbddbd", "fmi3ExitInitializationMode": "i:p", "fmi3EnterEventMode": "i:p",
    "fmi3Terminate": "i:p", "fmi3Reset": "i:p",
    **{f"fmi3Get{t}": "i:ppzpz" for t in _TYPES3}, **{f"fmi3Set{t}": "i:ppzpz" for t in _TYPES3},
    "fmi3GetBinary": "i:ppzppz", "fmi3SetBinary": "i:ppzppz", "fmi3GetClock": "i:ppzp", "fmi3SetClock": "i:ppzp",
    "fmi3GetNumberOfVariableDependencies": "i:pup", "fmi3GetVariableDependencies": "i:puppppz",
    "fmi3GetFMUState": "i:pp", "fmi3SetFMUState": "i:pp", "fmi3FreeFMUState": "i:pp",
    "fmi3SerializedFMUStateSize": "i:ppp", "fmi3SerializeFMUState": "i:pppz", "fmi3DeserializeFMUState": "i:ppzp",
    "fmi3GetDirectionalDerivative": "i:ppzpzpzpz", "fmi3GetAdjointDerivative": "i:ppzpzpzpz",
    "fmi3EnterConfigurationMode": "i:p", "fmi3ExitConfigurationMode": "i:p",
    "fmi3GetIntervalDecimal": "i:ppzpp", "fmi3GetIntervalFraction": "i:ppzppp", "fmi3GetShiftDecimal": "i:ppzp",
    "fmi3GetShiftFraction": "i:ppzpp", "fmi3SetIntervalDecimal": "i:ppzp", "fmi3SetIntervalFraction": "i:ppzpp",
    "fmi3SetShiftDecimal": "i:ppzp", "fmi3SetShiftFraction": "i:ppzpp", "fmi3EvaluateDiscreteStates": "i:p",
    "fmi3UpdateDiscreteStates": "i:ppppppp", "fmi3EnterContinuousTimeMode": "i:p",
    "fmi3CompletedIntegratorStep": "i:pbpp", "fmi3SetTime": "i:pd", "fmi3SetContinuousStates": "i:ppz",
    "fmi3GetContinuousStateDerivatives": "i:ppz", "fmi3GetEventIndicators": "i:ppz",
    "fmi3GetContinuousStates": "i:ppz", "fmi3GetNominalsOfContinuousStates": "i:ppz",
    "fmi3GetNumberOfEventIndicators": "i:pp", "fmi3GetNumberOfContinuousStates": "i:pp",
    "fmi3EnterStepMode": "i:p", "fmi3GetOutputDerivatives": "i:ppzppz", "fmi3DoStep": "i:pddbpppp",
    "fmi3ActivateModelPartition": "i:pud",
}

LOG2 = CFUNCTYPE(None, c_void_p, c_char_p, c_int, c_char_p, c_char_p)   # variadic in C: the fixed part
ALLOC2 = CFUNCTYPE(c_void_p, c_size_t, c_size_t)
FREE2 = CFUNCTYPE(None, c_void_p)
STEPFIN2 = CFUNCTYPE(None, c_void_p, c_int)
LOG3 = CFUNCTYPE(None, c_void_p, c_int, c_char_p, c_char_p)


class Callbacks2(ctypes.Structure):
    _fields_ = [("logger", LOG2), ("allocateMemory", ALLOC2), ("freeMemory", FREE2),
                ("stepFinished", c_void_p), ("componentEnvironment", c_void_p)]


_libc = ctypes.CDLL(None)
_libc.calloc.restype = c_void_p
_libc.calloc.argtypes = [c_size_t, c_size_t]
_libc.free.argtypes = [c_void_p]


class Library:
    """One FMU binary, with the prototypes of every function it exports."""

    def __init__(self, folder: str, model: str, edition: int):
        plat = "linux64" if edition == 2 else "x86_64-linux"
        self.path = os.path.join(folder, "binaries", plat, model + ".so")
        self.dll = ctypes.CDLL(self.path)
        self.edition = edition
        self.status = STATUS2 if edition == 2 else STATUS3
        self.fns = {}
        for name, sig in (FMI2 if edition == 2 else FMI3).items():
            try:
                f = getattr(self.dll, name)
            except AttributeError:
                continue
            res, args = sig.split(":")
            f.restype = None if res == "v" else _T[res]
            f.argtypes = [_T[a] for a in args]
            self.fns[name] = f

    def close(self):
        """Unload as FMPy does after each simulation (``dlclose``)."""
        import _ctypes
        _ctypes.dlclose(self.dll._handle)


# ---- scratch memory the calls write into ---------------------------------------------------------------
def buf(nbytes: int = 4096):
    return (c_char * nbytes)()


def vr_array(vrs):
    return (c_uint * max(len(vrs), 1))(*vrs)


def f64(values, n=None):
    n = len(values) if n is None else n
    return (c_double * max(n, 1))(*values)


def ptr(x) -> int | None:
    return None if x is None else addressof(x)


class Host:
    """One case: the library, the instance, the log, the results."""

    def __init__(self, case, lib: Library):
        self.case, self.lib, self.ed = case, lib, case["edition"]
        v = case["vars"]
        self.params = {vr: val for vr, val in v["params"]}
        self.inputs = {vr: val for vr, val in v["inputs"]}
        self.outputs = list(v["outputs"])
        self.all_vrs = ([v["independent"]] if v.get("independent") is not None else []) + \
            list(self.params) + list(self.inputs) + self.outputs
        self.log: list[list] = []
        self.calls: list[list] = []       # [label, status, values]
        self.inst = None
        self.keep = []                    # ctypes objects that must outlive the instance
        self.states = {}                  # name -> c_void_p (an FMU state pointer the host holds)
        self.uri = "file://" + os.path.join(case["dir"], "resources")

    # -- calling -----------------------------------------------------------------------------------
    def fn(self, name):
        return self.lib.fns.get(name)

    def call(self, label, name, *args, values=None):
        f = self.fn(name)
        if f is None:
            self.calls.append([label, "absent", None])
            return "absent"
        try:
            r = f(*args)
        except SystemError as exc:   # the FMU returned with a Python exception set: a Python host breaks
            self.calls.append([label, "PythonError", str(exc)[:200]])
            return "PythonError"
        st = self.lib.status.get(r, f"?{r}") if isinstance(r, int) else r
        self.calls.append([label, st, values() if (values and st in ("OK", "Warning")) else None])
        return st

    def p(self, name):
        return f"fmi{self.ed}{name}"

    # -- logging -----------------------------------------------------------------------------------
    def logger(self):
        if self.ed == 2:
            def log2(env, name, status, category, message):
                self.log.append([STATUS2.get(status, status), (name or b"").decode("utf-8", "replace"),
                                 (message or b"").decode("utf-8", "replace")])
            return LOG2(log2)

        def log3(env, status, category, message):
            self.log.append([STATUS3.get(status, status), "", (message or b"").decode("utf-8", "replace")])
        return LOG3(log3)

    def callbacks2(self, logger=True, functions=True):
        if not functions:
            return None
        cb = Callbacks2()
        if logger:
            cb.logger = self.logger()
        cb.allocateMemory = ALLOC2(lambda n, s: _libc.calloc(n, s))
        cb.freeMemory = FREE2(lambda p: _libc.free(p))
        cb.componentEnvironment = None
        self.keep.append(cb)
        return cb

    def instantiate(self, name=None, logger=True, functions=True, token=None, uri="default", env=None):
        name = self.case["name"] if name is None else name
        bname = None if name is None else name.encode("utf-8")
        tok = (self.case["token"] if token is None else token).encode()
        uri = self.uri if uri == "default" else uri
        buri = None if uri is None else uri.encode()
        if self.ed == 2:
            f = self.fn("fmi2Instantiate")
            cb = self.callbacks2(logger, functions)
            inst = f(bname, 1, tok, buri, None if cb is None else addressof(cb), 0, 1)
        else:
            log = self.logger() if logger else None
            self.keep.append(log)
            f = self.fn("fmi3InstantiateCoSimulation")
            resdir = None if uri is None else os.path.join(self.case["dir"], "resources") + "/"
            inst = f(bname, tok, None if resdir is None else resdir.encode(), False, True, False, False, None, 0,
                     env, cast(log, c_void_p) if log else None, None)
        return inst

    # -- the ordinary sequence ---------------------------------------------------------------------
    def set_f64(self, label, vrs, values):
        a, v = vr_array(vrs), f64(values)    # kept alive until the call returns
        if self.ed == 2:
            return self.call(label, "fmi2SetReal", self.inst, ptr(a), len(vrs), ptr(v))
        return self.call(label, "fmi3SetFloat64", self.inst, ptr(a), len(vrs), ptr(v), len(vrs))

    def get_f64(self, label, vrs):
        out = f64([0.0] * len(vrs))
        a = vr_array(vrs)
        name = "fmi2GetReal" if self.ed == 2 else "fmi3GetFloat64"
        args = (self.inst, ptr(a), len(vrs), ptr(out)) + (() if self.ed == 2 else (len(vrs),))
        return self.call(label, name, *args, values=lambda: [repr(out[i]) for i in range(len(vrs))])

    def enter_init(self, label="enter_init"):
        if self.ed == 2:
            self.call(label.split(":")[0] + ":setup_experiment", "fmi2SetupExperiment", self.inst, 0, 0.0, 0.0, 0,
                      0.0)
            return self.call(label, "fmi2EnterInitializationMode", self.inst)
        return self.call(label, "fmi3EnterInitializationMode", self.inst, False, 0.0, 0.0, False, 0.0)

    def do_step(self, label, t, h=STEP):
        if self.ed == 2:
            return self.call(label, "fmi2DoStep", self.inst, t, h, 1)
        flags = [c_bool() for _ in range(3)]
        last = c_double()
        return self.call(label, "fmi3DoStep", self.inst, t, h, True, *[addressof(f) for f in flags], addressof(last))

    def simple(self, label, fn):
        return self.call(label, self.p(fn), self.inst)

    def to_state(self, state, prefix="setup"):
        """Bring the fresh instance to ``state``; the statuses go into ``calls`` as ``<prefix>:...``."""
        self.time = 0.0
        if state == "instantiated":
            return
        self.enter_init(f"{prefix}:enter_init")
        if self.params:
            self.set_f64(f"{prefix}:set_params", list(self.params), list(self.params.values()))
        if self.inputs:
            self.set_f64(f"{prefix}:set_inputs", list(self.inputs), list(self.inputs.values()))
        if state == "init":
            return
        if state == "error" and not self.inputs:
            bad = self.case["bad_param"]
            self.set_f64(f"{prefix}:set_bad_param", [bad[0]], [bad[1]])
            self.simple("provoke:exit_init", "ExitInitializationMode")
            return
        self.simple(f"{prefix}:exit_init", "ExitInitializationMode")
        self.do_step(f"{prefix}:step", 0.0)
        self.time = STEP
        if state == "error":
            vr = list(self.inputs)[0]
            self.set_f64(f"{prefix}:set_nan_input", [vr], [math.nan])
            self.do_step("provoke:step", self.time)
        elif state == "terminated":
            self.simple(f"{prefix}:terminate", "Terminate")

    def probe(self, label="probe", reset=True):
        """Reset, initialise, step: the outputs must be a fresh instance's (``reset=False``: this is one)."""
        if reset:
            self.simple(f"{label}:reset", "Reset")
        self.to_state("step", prefix=label)
        if not reset:   # the reference also gives the outputs after one step (the cases' step mode)
            self.get_f64(f"{label}:outputs1", self.outputs)
        for k in range(1, PROBE_STEPS):
            self.do_step(f"{label}:step", k * STEP)
        self.get_f64(f"{label}:outputs", self.outputs)


def main(path: str) -> None:
    with open(path) as fh:
        cases = json.load(fh)
    libs: dict[tuple, Library] = {}
    for case in cases:
        key = (case["dir"], case["model"], case["edition"])
        if key not in libs:
            libs[key] = Library(case["dir"], case["model"], case["edition"])
        h = Host(case, libs[key])
        result = {"id": case["id"]}
        try:
            from tests.fmu.conformance import ops   # the operations on an instance
            ops.run_case(h, case, result)
        except Exception as exc:  # the driver's own failure: report it, it is a failing case too
            result["driver_error"] = f"{type(exc).__name__}: {exc}"
        result["calls"], result["log"] = h.calls, h.log
        print(json.dumps(result), flush=True)
    # a normal exit: a crash while the process ends shows as its exit status (the parent reports it)


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    main(sys.argv[1])
