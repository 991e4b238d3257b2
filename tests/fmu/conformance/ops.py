"""The operations a conformance case performs on an instance (run by driver.py, in the child process).

Every FMI call goes through :meth:`driver.Host.call`, which records ``[label, status, values]``; the parent
(:mod:`tests.fmu.conformance.spec`) knows what each label must give.  ``invoke`` builds the arguments of any
FMI function for a *variant*:

``legal``        what a careful host passes (value references and values from the case);
``null_vr0``     NULL value-reference and value arrays with a count of 0 (allowed: nothing to do);
``empty``        non-NULL arrays with a count of 0;
``oob``          a value reference that no variable has;
``null_values``  a real value-reference array but NULL for the values (not allowed: must not crash);
``short_nvalues`` FMI 3.0: ``nValues`` one less than the variables need;
``wrong_len``    ``nContinuousStates`` = 5 for an FMU without states;
``null_instance`` NULL for the instance.
"""
from __future__ import annotations

import ctypes
import gc
import os
import resource
import shutil
import tempfile
import zipfile
from ctypes import addressof, c_bool, c_char_p, c_double, c_int, c_size_t, c_void_p

from tests.fmu.conformance.driver import FMI2, FMI3, STEP, Library, buf, f64, ptr, vr_array

_CTYPE2 = {"Real": c_double, "Integer": c_int, "Boolean": c_int, "String": c_char_p}
_CTYPE3 = {"Float32": ctypes.c_float, "Float64": c_double, "Int8": ctypes.c_int8, "UInt8": ctypes.c_uint8,
           "Int16": ctypes.c_int16, "UInt16": ctypes.c_uint16, "Int32": ctypes.c_int32, "UInt32": ctypes.c_uint32,
           "Int64": ctypes.c_int64, "UInt64": ctypes.c_uint64, "Boolean": c_bool, "String": c_char_p}
PCT = b"%s%s%s%s%s%s%s%s"
OOB_VR = 987654


def typed(fn: str):
    """('Get'|'Set', type) of a typed variable access function, else None."""
    for kind in ("Get", "Set"):
        t = fn[4 + len(kind):] if fn[4:].startswith(kind) else None
        if t and t in (_CTYPE2 if fn.startswith("fmi2") else _CTYPE3):
            return kind, t
    return None


def generic_args(h, sig: str, variant: str):
    """Arguments for a function the FMU does not support: scratch buffers, counts of 1 (5 for wrong_len)."""
    args, scratch = [], []
    for k, a in enumerate(sig):
        if k == 0 and a == "p":
            args.append(None if variant == "null_instance" else h.inst)
        elif a == "p":
            b = buf(8192)
            scratch.append(b)
            args.append(addressof(b))
        elif a == "z":
            args.append(5 if variant == "wrong_len" else 1)
        elif a == "d":
            args.append(0.0)
        elif a in "ib":
            args.append(1 if a == "i" else True)
        elif a == "u":
            args.append(h.outputs[0] if h.outputs else 0)
        else:
            args.append(None)
    h.keep.extend(scratch)
    return args


def take_state(h, label="pre:get_state"):
    """A state of the instance (``s.value`` is None if that failed: the caller stops there, the failed
    pre-call says why, rather than passing a NULL state on)."""
    s = c_void_p()
    h.call(label, h.p("GetFMUstate" if h.ed == 2 else "GetFMUState"), h.inst, addressof(s))
    h.keep.append(s)
    return s


def serialize(h, s, label="pre"):
    n = c_size_t()
    h.call(f"{label}:size", h.p("SerializedFMUstateSize" if h.ed == 2 else "SerializedFMUStateSize"), h.inst, s,
           addressof(n))
    data = buf(max(n.value, 1))
    h.call(f"{label}:serialize", h.p("SerializeFMUstate" if h.ed == 2 else "SerializeFMUState"), h.inst, s,
           addressof(data), n.value)
    return data, n.value


def invoke(h, op):
    """Call ``op['fn']`` with the arguments of ``op['variant']``; the status goes to ``h.calls``."""
    fn, variant, label = op["fn"], op.get("variant", "legal"), op.get("label", "call")
    ed = h.ed
    inst = None if variant == "null_instance" else h.inst
    sig = (FMI2 if ed == 2 else FMI3)[fn].split(":")[1]
    if fn not in h.lib.fns:
        h.calls.append([label, "absent", None])
        return
    short = fn[4:]
    if short in ("GetTypesPlatform", "GetVersion"):
        h.calls.append([label, "string", h.lib.fns[fn]().decode()])
        return
    t = typed(fn)
    if t:
        return typed_call(h, op, fn, t, variant, inst, label)
    if short == "SetDebugLogging":
        cats = (c_char_p * 1)(op.get("category", "logStatusError").encode())
        n = 1 if variant == "categories" else 0
        return h.call(label, fn, inst, 1, n, addressof(cats) if n else None)
    if short == "FreeInstance":
        h.lib.fns[fn](inst)
        h.calls.append([label, "void", None])
        if inst is not None:
            h.inst = None
        return
    if short in ("Instantiate", "InstantiateCoSimulation"):   # a second instance, beside this one
        other = h.instantiate(name=op.get("name", "other"), logger=True)
        h.calls.append([label, "instance" if other else "NULL", None])
        if other:
            h.lib.fns[h.p("FreeInstance")](other)
        return
    if short in ("InstantiateModelExchange", "InstantiateScheduledExecution"):
        log = h.logger()
        h.keep.append(log)
        res = (os.path.join(h.case["dir"], "resources") + "/").encode()
        common = (b"other", h.case["token"].encode(), res, False, True)
        if short == "InstantiateModelExchange":
            other = h.lib.fns[fn](*common, None, ctypes.cast(log, c_void_p))
        else:
            other = h.lib.fns[fn](*common, None, ctypes.cast(log, c_void_p), None, None, None)
        h.calls.append([label, "instance" if other else "NULL", None])
        if other:
            h.lib.fns[h.p("FreeInstance")](other)
        return
    if short == "SetupExperiment":
        return h.call(label, fn, inst, 0, 0.0, 0.0, 0, 0.0)
    if short == "EnterInitializationMode" and ed == 3:
        return h.call(label, fn, inst, False, 0.0, 0.0, False, 0.0)
    if short == "DoStep":
        saved, h.inst = h.inst, inst
        st = h.do_step(label, h.time)
        h.inst = saved
        if st == "OK":
            h.time += STEP
        return
    if short in ("GetFMUstate", "GetFMUState"):
        s = c_void_p()
        return h.call(label, fn, inst, None if variant == "null_values" else addressof(s),
                      values=lambda: [bool(s.value)])
    if short in ("SetFMUstate", "SetFMUState"):
        s = take_state(h)
        if not s.value:
            return
        return h.call(label, fn, inst, None if variant == "null_values" else s)
    if short in ("FreeFMUstate", "FreeFMUState"):
        s = take_state(h)
        if not s.value:
            return
        return h.call(label, fn, inst, None if variant == "null_values" else addressof(s),
                      values=lambda: [s.value is None])
    if short in ("SerializedFMUstateSize", "SerializedFMUStateSize"):
        s = take_state(h)
        if not s.value:
            return
        n = c_size_t()
        return h.call(label, fn, inst, s, None if variant == "null_values" else addressof(n),
                      values=lambda: [n.value > 0])
    if short in ("SerializeFMUstate", "SerializeFMUState"):
        s = take_state(h)
        if not s.value:
            return
        n = c_size_t()
        h.call("pre:size", h.p("SerializedFMUstateSize" if h.ed == 2 else "SerializedFMUStateSize"), h.inst, s,
               addressof(n))
        size = n.value - 1 if variant == "short_buffer" else n.value
        data = buf(max(size, 1))
        return h.call(label, fn, inst, s, addressof(data), size)
    if short in ("DeSerializeFMUstate", "DeserializeFMUState"):
        s = take_state(h)
        if not s.value:
            return
        data, size = serialize(h, s)
        if h.calls[-1][1] != "OK":
            return
        if variant == "garbage":
            data = buf(size)
            ctypes.memmove(data, b"\x80\x04%s%s%n" * (size // 8 + 1), size)
        if variant == "short_buffer":
            size = size // 2
        if variant == "zero":
            size = 0
        out = c_void_p()
        h.keep.append(out)
        return h.call(label, fn, inst, addressof(data), size, None if variant == "null_values" else addressof(out))
    if ed == 2 and short == "GetDirectionalDerivative":
        unk, kn = vr_array(h.outputs[:1]), vr_array((list(h.inputs) or list(h.params))[:1])
        seed, out = f64([1.0]), f64([0.0])
        return h.call(label, fn, inst, ptr(unk), 1, ptr(kn), 1, ptr(seed), ptr(out))
    if ed == 2 and short in ("SetRealInputDerivatives", "GetRealOutputDerivatives"):
        vrs = h.outputs[:1] if short.startswith("Get") else (list(h.inputs) or list(h.params))[:1]
        order, val, a = (c_int * 1)(1), f64([0.0]), vr_array(vrs)
        return h.call(label, fn, inst, ptr(a), 1, ptr(order), ptr(val))
    if ed == 2 and short in ("GetStatus", "GetRealStatus", "GetIntegerStatus", "GetBooleanStatus",
                             "GetStringStatus"):
        kind = {"GetStatus": 0, "GetRealStatus": 2, "GetIntegerStatus": 0, "GetBooleanStatus": 3,
                "GetStringStatus": 1}[short]
        out = buf(64)
        return h.call(label, fn, inst, kind, addressof(out))
    if sig == "p":
        st = h.call(label, fn, inst)
        return st
    return h.call(label, fn, *generic_args(h, sig, variant))


def typed_call(h, op, fn, t, variant, inst, label):
    kind, typ = t
    ctype = (_CTYPE2 if h.ed == 2 else _CTYPE3)[typ]
    vrs = list(op.get("vrs", []))
    if variant == "oob":
        vrs = [OOB_VR]
    n = 0 if variant in ("null_vr0", "empty") else len(vrs)
    if kind == "Get":
        values = (ctype * max(len(vrs), 1))()
    elif typ in ("Real", "Float64", "Float32"):
        values = (ctype * max(len(vrs), 1))(*op.get("values", [0.0] * len(vrs)))
    elif typ == "String":
        values = (ctype * max(len(vrs), 1))(*([op.get("string", PCT.decode()).encode()] * len(vrs)))
    else:
        values = (ctype * max(len(vrs), 1))(*([1] * len(vrs)))
    a = vr_array(vrs)
    vr_p = None if variant == "null_vr0" else addressof(a)
    val_p = None if variant in ("null_vr0", "null_values") else addressof(values)
    args = [inst, vr_p, n, val_p]
    if h.ed == 3:
        args.append(n - 1 if variant == "short_nvalues" else n)
    want = (lambda: [repr(values[i]) for i in range(n)]) if kind == "Get" and typ in ("Real", "Float64") else None
    h.keep.append((a, values))
    return h.call(label, fn, *args, values=want)


# ---- whole cases -------------------------------------------------------------------------------------
def run_case(h, case, result):
    kind = case.get("kind", "call")
    if kind == "fuzz":
        return fuzz(h, case, result)
    if kind == "replay":
        from tests.fmu.conformance.fuzz import replay
        return replay(h, case, result)
    if kind == "reload":
        return reload_memory(h, case, result)
    if kind == "instantiate":
        return instantiate_case(h, case, result)
    h.inst = h.instantiate()
    result["instantiated"] = bool(h.inst)
    if not h.inst:
        return
    if kind == "fresh":   # the reference: a new instance in a new process, initialised and stepped
        result["exports"] = sorted(h.lib.fns)
        h.probe(reset=False)
        h.lib.fns[h.p("FreeInstance")](h.inst)
        return
    h.to_state(case["state"])
    for op in case.get("ops", []):
        OPS[op["op"]](h, op)
    if case.get("probe") and h.inst:
        h.probe()
    if h.inst:
        h.lib.fns[h.p("FreeInstance")](h.inst)
        h.inst = None


def instantiate_case(h, case, result):
    """Instantiate with odd arguments (``case['inst']``); if an instance comes back, it must work."""
    a = case["inst"]
    h.inst = h.instantiate(name=a.get("name", case["name"]), logger=a.get("logger", True),
                           functions=a.get("functions", True), uri=a.get("uri", "default"),
                           env=a.get("env"))
    result["instantiated"] = bool(h.inst)
    if h.inst:
        if a.get("provoke"):
            h.to_state("error")
        h.probe()
        h.lib.fns[h.p("FreeInstance")](h.inst)
        h.inst = None


def op_state_roundtrip(h, op):
    """Take a state after ``op['at']`` steps, step on, restore it (raw or serialised), step again: the second
    run must equal the first (labels ``first`` and ``again``)."""
    via = op.get("via", "raw")
    s = take_state(h, "rt:get_state")
    if via == "serial":
        data, size = serialize(h, s, "rt")
    for k in range(op.get("steps", 3)):
        h.do_step("rt:step", h.time + k * STEP)
    h.get_f64("first", h.outputs)
    if op.get("set_params"):   # another parameter set before restoring: the state must bring its own back
        h.simple("rt:reset", "Reset")
        h.enter_init("rt:enter_init")
        vrs = [vr for vr, _ in op["set_params"]]
        h.set_f64("rt:other_params", vrs, [v for _, v in op["set_params"]])
        if h.inputs:
            h.set_f64("rt:inputs", list(h.inputs), list(h.inputs.values()))
        h.simple("rt:exit_init", "ExitInitializationMode")
    if via == "serial":
        s2 = c_void_p()
        h.keep.append(s2)
        h.call("rt:deserialize", h.p("DeSerializeFMUstate" if h.ed == 2 else "DeserializeFMUState"), h.inst,
               addressof(data), size, addressof(s2))
        s = s2
    h.call("rt:set_state", h.p("SetFMUstate" if h.ed == 2 else "SetFMUState"), h.inst, s)
    for k in range(op.get("steps", 3)):
        h.do_step("rt:step", h.time + k * STEP)
    h.get_f64("again", h.outputs)
    h.get_f64("again_params", list(h.params))


def op_double_free(h, op):
    """Free a state twice through the same host variable: the first free must set it to NULL, which makes the
    second a no-op (FMI 2.0 2.1.8: a NULL state is ignored)."""
    s = take_state(h)
    fn = h.p("FreeFMUstate" if h.ed == 2 else "FreeFMUState")
    h.call("free1", fn, h.inst, addressof(s), values=lambda: [s.value is None])
    h.call("free2", fn, h.inst, addressof(s))


def op_get_state_in_place(h, op):
    """GetFMUstate into an existing state ``op['n']`` times: no growth of Python objects, and the state holds
    the newest values (restoring it gives the outputs at the time of the last get)."""
    s = take_state(h)
    fn = h.p("GetFMUstate" if h.ed == 2 else "GetFMUState")
    n = op.get("n", 200)
    h.call("warm", fn, h.inst, addressof(s))
    gc.collect()
    before = len(gc.get_objects())
    statuses = set()
    for _ in range(n):
        statuses.add(h.lib.fns[fn](h.inst, addressof(s)))
    gc.collect()
    h.calls.append(["objects_per_get", "measure", [(len(gc.get_objects()) - before) / n]])
    h.calls.append(["repeat_status", "set", sorted(h.lib.status.get(x, str(x)) for x in statuses)])
    h.do_step("step", h.time)
    h.time += STEP
    h.get_f64("newest", h.outputs)
    h.call("get_again", fn, h.inst, addressof(s))
    h.do_step("step", h.time)
    h.call("restore", h.p("SetFMUstate" if h.ed == 2 else "SetFMUState"), h.inst, s)
    h.get_f64("restored", h.outputs)


def op_get_outputs(h, op):
    h.get_f64(op.get("label", "outputs"), op.get("vrs", h.outputs))


def op_simple(h, op):
    h.simple(op.get("label", op["fn"]), op["fn"])


def op_step(h, op):
    for _ in range(op.get("n", 1)):
        h.do_step(op.get("label", "step"), h.time)
        h.time += STEP


def op_set(h, op):
    h.set_f64(op.get("label", "set"), op["vrs"], op["values"])


OPS = {"call": invoke, "roundtrip": op_state_roundtrip, "double_free": op_double_free,
       "get_state_in_place": op_get_state_in_place, "get": op_get_outputs, "simple": op_simple, "step": op_step,
       "set": op_set}


# ---- random legal sequences --------------------------------------------------------------------------
def peak_rss_kb() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def rss_kb() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def fuzz(h, case, result):
    """Play ``case['script']`` (made by :func:`tests.fmu.conformance.fuzz.script`): each op's outputs go to
    ``result['reads']`` with the logical history that led to them; the parent replays those histories in a
    fresh process and compares."""
    from tests.fmu.conformance.fuzz import play
    play(h, case, result)


def reload_memory(h, case, result):
    """Load the FMU ``case['loads']`` times, each from a new extraction folder, as ``fmpy.simulate_fmu`` does
    (extract, dlopen, instantiate, initialise, step, free, dlclose, delete the folder); VmRSS after each."""
    rss = []
    for k in range(case["loads"]):
        if case.get("same_folder"):   # the control: the same folder each time (the guard's pool reuses)
            folder = case["dir"]
        else:
            folder = tempfile.mkdtemp(prefix="conf_reload_")
            with zipfile.ZipFile(case["fmu"]) as z:
                z.extractall(folder)
        lib = Library(folder, case["model"], case["edition"])
        one = dict(case, dir=folder)
        from tests.fmu.conformance.driver import Host
        g = Host(one, lib)
        g.inst = g.instantiate()
        g.to_state("step")
        g.get_f64("outputs" if k == 0 else "outputs_again", g.outputs)
        lib.fns[g.p("FreeInstance")](g.inst)
        h.calls.extend(c for c in g.calls if c[1] not in ("OK",) or c[0].startswith("outputs"))
        lib.close()
        if not case.get("same_folder"):
            shutil.rmtree(folder, ignore_errors=True)
        del g, lib
        gc.collect()
        rss.append(rss_kb())
    result["rss_kb"] = rss
