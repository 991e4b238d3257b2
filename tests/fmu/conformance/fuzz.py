"""Random LEGAL call sequences: a seeded script (made in the parent), played in one child, replayed in another.

The instance is in Step Mode between operations (reset, re-instantiation and reloading initialise at once),
so every call of a script is allowed by the standard.  Operations:

``inputs k``        set the inputs to the k-th scaling of the case's inputs;
``step h``          one ``DoStep`` of ``h``;
``get``             read the outputs (a *read*: compared with the replay);
``get_state s``     ``GetFMUstate`` into slot ``s`` (into the existing state if the slot holds one);
``set_state s``     restore slot ``s``;
``serialize s``     serialise slot ``s`` into byte slot ``s``; ``deserialize s`` the reverse (slot freed first);
``free_state s``    free slot ``s``;
``reset p``         ``Reset`` and initialise with parameter set ``p``;
``reinstantiate p`` free the instance, instantiate again (same name: the pool may hand it back), initialise;
``reload p``        free the instance, unload the library, extract the FMU into a new folder, load, initialise.

Each state carries the *history* that made it (parameter set, then input settings and step sizes); a read's
expected value is what a fresh instance gives after that history, computed by :func:`replay` in a separate
process.  Raw states die with their instance; serialised bytes survive re-instantiation and reloading.
"""
from __future__ import annotations

import gc
import random
import shutil
import tempfile
import zipfile
from ctypes import addressof, c_size_t, c_void_p

from tests.fmu.conformance.driver import STEP, Host, Library, buf

SCALES = (1.0, 0.5, -0.8)
STEPS = (STEP, STEP / 2, 2 * STEP)
SLOTS = 3


def script(seed: int, n_ops: int, has_inputs: bool) -> list[list]:
    """A random legal sequence of ``n_ops`` operations (seeded)."""
    rng = random.Random(seed)
    filled, serial = [False] * SLOTS, [False] * SLOTS
    params = 0          # the parameter set in use: a restart mostly switches it (a state then brings its own)
    ops: list[list] = []
    while len(ops) < n_ops:
        choices = [("step", 6), ("get", 3), ("get_state", 2), ("reset", 1.2), ("reinstantiate", 0.6),
                   ("reload", 0.2)]
        if has_inputs:
            choices.append(("inputs", 2))
        if any(filled):
            choices += [("set_state", 2), ("serialize", 1), ("free_state", 0.7)]
        if any(serial):
            choices.append(("deserialize", 1))
        names, weights = zip(*choices)
        op = rng.choices(names, weights)[0]
        if op == "step":
            ops.append([op, rng.choice(STEPS)])
        elif op == "inputs":
            ops.append([op, rng.randrange(len(SCALES))])
        elif op == "get":
            ops.append([op])
        elif op in ("reset", "reinstantiate", "reload"):
            params = 1 - params if rng.random() < 0.7 else params
            ops.append([op, params])
            if op != "reset":
                filled = [False] * SLOTS
        elif op == "get_state":
            s = rng.randrange(SLOTS)
            ops.append([op, s])
            filled[s] = True
        else:
            pool = [s for s in range(SLOTS) if (serial if op == "deserialize" else filled)[s]]
            s = rng.choice(pool)
            ops.append([op, s])
            if op == "serialize":
                serial[s] = True
            elif op == "deserialize":
                filled[s] = True
            elif op == "free_state":
                filled[s] = False
    ops.append(["get"])
    return ops


class Player:
    """Plays a script on one instance, keeping every state's history."""

    def __init__(self, h: Host, case):
        self.h, self.case = h, case
        self.sets = case["param_sets"]          # [[ [vr, value], ... ], ...]
        self.history: list = []
        self.states: list = [None] * SLOTS      # (c_void_p, history)
        self.bytes: list = [None] * SLOTS       # (buffer, size, history)
        self.reads: list = []
        self.folders: list[str] = []

    def fn(self, short2, short3=None):
        return self.h.p(short2 if self.h.ed == 2 else (short3 or short2))

    def init(self, p: int):
        h = self.h
        h.params = {vr: v for vr, v in self.sets[p]}
        h.inputs = {vr: v * SCALES[0] for vr, v in self.case["vars"]["inputs"]}
        h.to_state("init")
        h.simple("fz:exit_init", "ExitInitializationMode")
        h.time = 0.0
        self.history = [["init", p]]

    def new_instance(self, p: int):
        self.h.inst = self.h.instantiate()
        self.init(p)

    def op(self, name, arg=None):
        h = self.h
        if name == "step":
            h.do_step("fz:step", h.time, arg)
            h.time += arg
            self.history = self.history + [["step", arg]]
        elif name == "inputs":
            vrs = [vr for vr, _ in self.case["vars"]["inputs"]]
            h.set_f64("fz:inputs", vrs, [v * SCALES[arg] for _, v in self.case["vars"]["inputs"]])
            self.history = self.history + [["inputs", arg]]
        elif name == "get":
            before = len(h.calls)
            h.get_f64("fz:get", h.outputs)
            self.reads.append([self.history, h.calls[before][2]])
        elif name == "get_state":
            old = self.states[arg]
            s = old[0] if old else c_void_p()
            ok = h.call("fz:get_state", self.fn("GetFMUstate", "GetFMUState"), h.inst, addressof(s)) == "OK"
            self.states[arg] = (s, self.history, h.time) if ok else None   # the failure is reported
        elif name in ("set_state", "free_state", "serialize") and self.states[arg] is None:
            return                                                          # a failed get: nothing to use
        elif name == "deserialize" and self.bytes[arg] is None:
            return
        elif name == "set_state":
            s, hist, t = self.states[arg]
            h.call("fz:set_state", self.fn("SetFMUstate", "SetFMUState"), h.inst, s)
            self.history, h.time = hist, t
        elif name == "free_state":
            s = self.states[arg][0]
            h.call("fz:free_state", self.fn("FreeFMUstate", "FreeFMUState"), h.inst, addressof(s))
            self.states[arg] = None
        elif name == "serialize":
            s, hist, t = self.states[arg]
            n = c_size_t()
            h.call("fz:size", self.fn("SerializedFMUstateSize", "SerializedFMUStateSize"), h.inst, s, addressof(n))
            data = buf(max(n.value, 1))
            ok = h.call("fz:serialize", self.fn("SerializeFMUstate", "SerializeFMUState"), h.inst, s,
                        addressof(data), n.value) == "OK"
            self.bytes[arg] = (data, n.value, hist, t) if ok else None
        elif name == "deserialize":
            if self.states[arg]:
                self.op("free_state", arg)
            data, size, hist, t = self.bytes[arg]
            s = c_void_p()
            h.call("fz:deserialize", self.fn("DeSerializeFMUstate", "DeserializeFMUState"), h.inst,
                   addressof(data), size, addressof(s))
            self.states[arg] = (s, hist, t)
        elif name == "reset":
            h.simple("fz:reset", "Reset")
            self.init(arg)
        elif name in ("reinstantiate", "reload"):
            h.lib.fns[h.p("FreeInstance")](h.inst)
            self.states = [None] * SLOTS
            if name == "reload":
                folder = tempfile.mkdtemp(prefix="conf_fuzz_")
                with zipfile.ZipFile(self.case["fmu"]) as z:
                    z.extractall(folder)
                self.folders.append(folder)
                old = h.lib
                h.lib = Library(folder, self.case["model"], h.ed)
                h.uri = "file://" + folder + "/resources"
                h.case = dict(h.case, dir=folder)
                old.close()
            self.new_instance(arg)


def play(h: Host, case, result):
    from tests.fmu.conformance.ops import peak_rss_kb
    p = Player(h, case)
    p.new_instance(0)
    ops = case["script"]
    warm = max(1, len(ops) // 10)
    for k, (name, *arg) in enumerate(ops):
        p.op(name, *arg)
        if k == warm:
            gc.collect()
            result["rss_warm_kb"] = peak_rss_kb()
    gc.collect()
    result["rss_end_kb"] = peak_rss_kb()
    result["reads"] = p.reads
    h.lib.fns[h.p("FreeInstance")](h.inst)
    h.inst = None
    for f in p.folders:
        shutil.rmtree(f, ignore_errors=True)
    # the statuses of the whole run are in calls; keep only the ones that were not OK (the output is checked)
    h.calls[:] = [c for c in h.calls if c[1] != "OK"]


def replay(h: Host, case, result):
    """Each history of ``case['histories']`` on a fresh instance (one after the other, new name each)."""
    sets = case["param_sets"]
    inputs = case["vars"]["inputs"]
    out = []
    for k, hist in enumerate(case["histories"]):
        h.inst = h.instantiate(name=f"replay{k}")
        h.params = {vr: v for vr, v in sets[hist[0][1]]}
        h.inputs = {vr: v * SCALES[0] for vr, v in inputs}
        h.to_state("init")
        h.simple("rp:exit_init", "ExitInitializationMode")
        t = 0.0
        for ev, arg in hist[1:]:
            if ev == "step":
                h.do_step("rp:step", t, arg)
                t += arg
            else:
                h.set_f64("rp:inputs", [vr for vr, _ in inputs], [v * SCALES[arg] for _, v in inputs])
        before = len(h.calls)
        h.get_f64("rp:get", h.outputs)
        out.append(h.calls[before][2])
        h.lib.fns[h.p("FreeInstance")](h.inst)
        h.inst = None
    result["replayed"] = out
    h.calls[:] = [c for c in h.calls if c[1] != "OK"]
