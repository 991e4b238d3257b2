"""What the standards say each call must return, in each state, for these FMUs (co-simulation only).

The tables below are transcribed from the standards, not from our code:

* FMI 2.0 (2.0.x), section 4.2.4 "State Machine of Calling Sequence from Master to Slave", the table of
  which function may be called in which state (columns instantiated, initializationMode, stepComplete, ...,
  terminated, error).  ``step`` here is *stepComplete*; ``error`` is the state after a call returned
  fmi2Error.  The getters (``fmi2Get{Real,...}``, ``fmi2GetDirectionalDerivative``,
  ``fmi2GetRealOutputDerivatives``) are allowed in *error* "always, but retrieved values are usable for
  debugging only" (footnote 7), and so are the FMU-state functions, ``fmi2Reset`` and
  ``fmi2FreeInstance``.  ``fmi2Set{Real,...}`` is allowed in instantiated (variables with initial exact or
  approx: our parameters), initializationMode (those and inputs) and stepComplete (inputs and tunable
  parameters: our parameters are fixed).  Section 2.1.3: fmi2Discard is only for the listed functions
  (fmi2Get*Status among them: "returned also if the slave is not able to return the required status
  information"); section 2.1.8: ``fmi2FreeFMUstate`` "returns a null pointer in argument FMUstate" and
  ignores a null state, ``fmi2GetFMUstate`` with ``*FMUstate != NULL`` gets a state "that has not been
  modified since" and typically reuses its memory.
* FMI 3.0, section 2.3.1 (modelica/fmi-standard, docs/2_3_common_states.adoc): "If any function called in
  super state FMUStateSetable returns fmi3Error, the FMU enters state Terminated"; in Terminated the
  fmi3Get{VariableType} calls are allowed ("If Terminated is entered because of an fmi3Error return value,
  retrieved values should only be used for debugging purposes"), with the FMU-state functions,
  fmi3Reset, fmi3FreeInstance and fmi3SetDebugLogging (allowed in the whole super state).  In Instantiated
  fmi3Set is allowed for variables with initial exact/approx and fmi3Get gives "start values as defined in
  modelDescription.xml"; fmi3Terminate is allowed in the super state Initialized (Step Mode here);
  fmi3EnterEventMode only when the instance was created with eventModeUsed (ours are not: it is
  fmi3False); the Model Exchange functions "can only be called in Model Exchange";
  fmi3EnterConfigurationMode "must not be called if the FMU contains no structural parameter";
  fmi3InstantiateModelExchange / ScheduledExecution are "allowed ... only if modelDescription.xml includes"
  that element (ours do not: the FMU must refuse, NULL).

(The FMI 3.0 sentences are quoted from the standard's source text; the FMI 2.0 table is transcribed from the
2.0.x document, whose text was not at hand in searchable form: check a disagreement against its table
in section 4.2.4 before changing code.)

The interpretation taken where the text leaves room:

* A call that is not allowed in a state, or that needs a capability the modelDescription does not declare
  (providesDirectionalDerivative, maxOutputDerivativeOrder > 0, clocks, structural parameters, Model
  Exchange, Scheduled Execution, per-element dependencies, a variable of that type), returns fmi2Error /
  fmi3Error -- never OK (that would be a wrong answer), never Fatal (nothing is corrupted by refusing), never
  a crash.
* Allowed calls in *error* return OK (the standard allows them; their values are not checked).
* After any call, allowed or not, ``fmi2Reset``/``fmi3Reset`` (allowed in every one of these states) must
  bring the instance back: a reset instance, initialised and stepped, gives the outputs of a fresh instance
  in a fresh process.  Whether an illegal call itself moves the instance to *error*/Terminated (FMI 3.0 says
  it does, Reference-FMUs stay where they are) is not checked.
* fmi2SetRealInputDerivatives with canInterpolateInputs = false may be ignored (OK) or refused (Error).
"""
from __future__ import annotations

STATES = ("instantiated", "init", "step", "terminated", "error")
ALL = frozenset(STATES)
OK, ERR = frozenset({"OK"}), frozenset({"Error"})

_T2 = ("Real", "Integer", "Boolean", "String")
_T3 = ("Float32", "Float64", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32", "Int64", "UInt64",
       "Boolean", "String")
STATE_FNS2 = ("GetFMUstate", "SetFMUstate", "FreeFMUstate", "SerializedFMUstateSize", "SerializeFMUstate",
              "DeSerializeFMUstate")
STATE_FNS3 = ("GetFMUState", "SetFMUState", "FreeFMUState", "SerializedFMUStateSize", "SerializeFMUState",
              "DeserializeFMUState")
ME2 = ("EnterEventMode", "NewDiscreteStates", "EnterContinuousTimeMode", "CompletedIntegratorStep", "SetTime",
       "SetContinuousStates", "GetDerivatives", "GetEventIndicators", "GetContinuousStates",
       "GetNominalsOfContinuousStates")

#: FMI 2.0: the states in which each function is allowed (co-simulation, section 4.2.4)
ALLOWED2: dict[str, frozenset] = {
    "SetDebugLogging": ALL, "Instantiate": ALL, "FreeInstance": ALL, "Reset": ALL,
    "SetupExperiment": frozenset({"instantiated"}), "EnterInitializationMode": frozenset({"instantiated"}),
    "ExitInitializationMode": frozenset({"init"}), "Terminate": frozenset({"step"}),
    **{f"Get{t}": frozenset({"init", "step", "terminated", "error"}) for t in _T2},
    **{f"Set{t}": frozenset({"instantiated", "init", "step"}) for t in _T2},
    **{f: ALL for f in STATE_FNS2},
    "GetDirectionalDerivative": frozenset({"init", "step", "terminated", "error"}),
    "SetRealInputDerivatives": frozenset({"instantiated", "init", "step"}),
    "GetRealOutputDerivatives": frozenset({"step", "terminated", "error"}),
    "DoStep": frozenset({"step"}), "CancelStep": frozenset(),   # only in stepInProgress (asynchronous steps)
    **{f"Get{k}Status": frozenset({"step", "terminated"}) for k in ("", "Real", "Integer", "Boolean", "String")},
    **{f: frozenset() for f in ME2},
}
#: FMI 3.0: the states in which each function is allowed (co-simulation with eventModeUsed = false)
ALLOWED3: dict[str, frozenset] = {
    "SetDebugLogging": ALL, "FreeInstance": ALL, "Reset": ALL, "InstantiateCoSimulation": ALL,
    "EnterInitializationMode": frozenset({"instantiated"}), "ExitInitializationMode": frozenset({"init"}),
    "Terminate": frozenset({"step"}), "DoStep": frozenset({"step"}),
    **{f"Get{t}": ALL for t in _T3},
    **{f"Set{t}": frozenset({"instantiated", "init", "step"}) for t in _T3},
    **{f: ALL for f in STATE_FNS3},
}
#: functions whose capability our FMUs do not declare: fmi2Error/fmi3Error whatever the state
UNSUPPORTED2 = frozenset({"GetDirectionalDerivative", "GetRealOutputDerivatives", "CancelStep", *ME2})
#: the string functions (no instance)
STRINGS = {"fmi2GetTypesPlatform": "default", "fmi2GetVersion": "2.0", "fmi3GetVersion": "3.0"}


def functions(edition: int) -> list[str]:
    """Every function of fmi2Functions.h / fmi3Functions.h, by full name."""
    from tests.fmu.conformance.driver import FMI2, FMI3
    return list(FMI2 if edition == 2 else FMI3)


def short(fn: str) -> str:
    return fn[4:]


def typed(fn: str):
    from tests.fmu.conformance.ops import typed as t
    return t(fn)


def real(edition: int) -> str:
    return "Real" if edition == 2 else "Float64"


def call_vrs(info, fn: str, state: str) -> dict:
    """The value references (and values) a careful host passes to a typed call in ``state``."""
    v = info.vars
    params, inputs, outputs = v["params"], v["inputs"], v["outputs"]
    kind, _ = typed(fn)
    if kind == "Get":
        if info.edition == 3 and state == "instantiated":   # start values only (outputs are calculated)
            return {"vrs": [vr for vr, _ in params + inputs]}
        indep = [v["independent"]] if v.get("independent") is not None else []
        return {"vrs": indep + [vr for vr, _ in params + inputs] + outputs}
    pairs = {"instantiated": params, "init": params + inputs}.get(state, inputs or params)
    return {"vrs": [vr for vr, _ in pairs], "values": [x for _, x in pairs]}


def set_is_legal(info, state: str) -> bool:
    """Does :func:`call_vrs` give variables that may be set in ``state``?  (After exit from initialisation
    only inputs may be set: an FMU without inputs (SignalSource) gets its fixed parameters, which must fail.)"""
    return state in ("instantiated", "init") or (state == "step" and bool(info.vars["inputs"]))


def expected(info, fn: str, state: str, variant: str = "legal") -> frozenset:
    """The statuses the standard allows for ``fn`` called with ``variant`` arguments in ``state``."""
    ed, s = info.edition, short(fn)
    if fn in STRINGS:
        return frozenset({"string"})
    if s == "FreeInstance":
        return frozenset({"void"})
    if ed == 2 and s in ME2:
        return frozenset({"absent", "Error"})     # a co-simulation FMU need not export them
    if variant == "null_instance":
        return ERR
    if ed == 3 and s in ("InstantiateModelExchange", "InstantiateScheduledExecution"):
        return frozenset({"NULL"})
    if s in ("Instantiate", "InstantiateCoSimulation"):
        return frozenset({"instance"})
    allowed = (ALLOWED2 if ed == 2 else ALLOWED3).get(s, frozenset())
    if state not in allowed or (ed == 2 and s in UNSUPPORTED2):
        return ERR
    t = typed(fn)
    if t:
        kind, typ = t
        if variant in ("null_vr0", "empty"):
            return OK                              # nothing to get or set
        if variant in ("oob", "null_values", "short_nvalues") or typ != real(ed):
            return ERR
        if kind == "Set" and not set_is_legal(info, state):
            return ERR
        return OK
    if variant in ("short_buffer", "garbage", "zero", "null_values", "wrong_len"):
        return ERR
    if ed == 2 and s.endswith("Status"):
        return frozenset({"OK", "Discard"})
    if ed == 2 and s == "SetRealInputDerivatives":
        return frozenset({"OK", "Error"})
    return OK


#: labels of a case's own calls the parent checks against :func:`expected`; ``setup:``/``pre:`` calls must be OK
#: (they are allowed in every state they are used in), ``provoke:`` calls must be Error
def check_calls(result: dict, want: frozenset, label: str = "call") -> list[str]:
    """Problems with the statuses of one case (empty list: as the standard says)."""
    problems = []
    if "crash" in result:
        return [f"crashed: {result['crash'][:600]}"]
    if "driver_error" in result:
        problems.append(f"host saw: {result['driver_error']}")
    if result.get("exit"):
        problems.append(result["exit"][:400])
    if not result.get("instantiated", True):
        return problems + ["instantiation failed"]
    seen = False
    for lab, status, _ in result.get("calls", []):
        if status == "Fatal":
            problems.append(f"{lab}: fmi*Fatal")
        if lab.startswith(("setup:", "pre:", "setup_experiment")) and status != "OK":
            problems.append(f"{lab} gave {status}, not OK")
        elif lab.startswith("provoke:") and status != "Error":
            problems.append(f"{lab} gave {status}: the error to start from was not provoked")
        elif lab == label:
            seen = True
            if status not in want:
                problems.append(f"gave {status}, standard: {'/'.join(sorted(want))}")
    if not seen and want and "calls" in result:
        problems.append("the call was not made")
    return problems


def same(a: list | None, b: list | None) -> bool:
    """Two lists of values (as repr text) are equal: bit for bit, or numerically (-0.0 equals 0.0)."""
    if a is None or b is None or len(a) != len(b):
        return a == b
    return all(x == y or float(x) == float(y) for x, y in zip(a, b))


def probe_problems(result: dict, reference: list | None) -> list[str]:
    """The instance after the call: reset, initialised and stepped, it must give a fresh process's outputs."""
    calls = [c for c in result.get("calls", []) if c[0].startswith("probe:")]
    if not calls:
        return []
    bad = [f"{lab} gave {st}" for lab, st, _ in calls if st != "OK"]
    if bad:
        return ["afterwards not usable: " + ", ".join(bad[:3])]
    got = next(v for lab, st, v in calls if lab == "probe:outputs")
    if reference is not None and not same(got, reference):
        return [f"afterwards outputs differ from a fresh process's: {got[:4]}... vs {reference[:4]}..."]
    return []


def value_problems(info, fn: str, state: str, result: dict, after_one_step: list | None = None) -> list[str]:
    """A legal Real/Float64 get of parameters and inputs must read back what was set (or the start values);
    in step mode and terminated (one step taken) the outputs must be a fresh process's after one step."""
    if state == "error" or typed(fn) != ("Get", real(info.edition)):
        return []
    call = next((c for c in result.get("calls", []) if c[0] == "call"), None)
    if not call or call[1] != "OK" or not call[2]:
        return []
    vrs = call_vrs(info, fn, state)["vrs"]
    if state == "instantiated":
        want = dict(info.starts)
    else:
        want = {vr: x for vr, x in info.vars["params"] + info.vars["inputs"]}
    wrong = []
    n_out = len(info.vars["outputs"])
    if state in ("step", "terminated") and after_one_step is not None and not same(call[2][-n_out:], after_one_step):
        wrong.append(f"outputs {call[2][-n_out:][:3]}... after one step, a fresh process's {after_one_step[:3]}...")
    for vr, text in zip(vrs, call[2]):
        if vr in want and float(text) != want[vr]:
            wrong.append(f"{info.names[vr]} = {text}, set {want[vr]!r}")
    return [f"reads back wrong values: {', '.join(wrong)}"] if wrong else []


def printf_safe(message: str) -> bool:
    """An FMI 2.0 logger is printf-like (the message is its format): only ``%%`` may appear."""
    i = 0
    while i < len(message):
        if message[i] == "%":
            if message[i + 1:i + 2] != "%":
                return False
            i += 2
        else:
            i += 1
    return True


def log_problems(info, result) -> list[str]:
    if info.edition != 2:
        return []
    bad = [m for _, _, m in result.get("log", []) if not printf_safe(m)]
    return [f"logged a message that is not a safe printf format: {bad[0][:120]!r}"] if bad else []
