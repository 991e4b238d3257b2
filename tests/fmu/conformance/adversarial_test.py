"""Adversarial arguments: odd instance names and strings, NULLs, unknown value references, zero-length and
wrong-length arrays, calls of the wrong type, and the FMU-state memory contract.

Each class is a list of cases (:func:`classes`); every case runs in a child process (a crash fails it, with
the signal and stderr) and must give the status the standard defines (:mod:`tests.fmu.conformance.spec`), log
nothing a printf-style FMI 2.0 logger would misread, and leave an instance that, reset, gives a fresh
process's outputs.  The fast tier runs every class on one FMU per edition (seeded choice); ``-m slow`` on
all nine.
"""
from __future__ import annotations

import random

import pytest

from tests.fmu.conformance import runner, spec
from tests.fmu.conformance.conftest import report
from tests.fmu.conformance.ops import OOB_VR

SEED = 1919
#: instance names a host may pass: a printf format in all its forms, non-ASCII, empty, 10,000 characters
NAMES = ["50%load", "%s%s%s%s%s%s%s%s", "%n%n", "Ventil_äöü_液压_🚀", "", "x" * 10_000]


def name_problems(info, result, name) -> list[str]:
    """The error message the FMU logged about its failure names the instance exactly as the host named it."""
    if not result.get("instantiated") or not name or len(name) > 200:
        return []
    texts = [m.replace("%%", "%") if info.edition == 2 else m for st, _, m in result.get("log", [])
             if st == "Error"]
    if not texts:
        return ["no error was logged for the provoked error"]
    if not any(name in t for t in texts):
        return [f"no error message holds the instance name {name!r}: {texts[0][:120]!r}"]
    if info.edition == 2 and any(n != name for st, n, _ in result.get("log", [])):
        return ["the logger got another instanceName than the instance's"]
    return []


def call(fn, variant="legal", **kw):
    return dict(op="call", fn=fn, variant=variant, **kw)


def p(info, short2, short3=None):
    return f"fmi{info.edition}" + (short2 if info.edition == 2 else (short3 or short2))


def classes(info) -> dict[str, list[tuple[dict, object]]]:
    """{class: [(case, checker)]}; a checker takes the result and returns a list of problems."""
    ed, real = info.edition, spec.real(info.edition)
    get, set_ = f"fmi{ed}Get{real}", f"fmi{ed}Set{real}"
    n = 0

    def case(state, ops, probe=True, **kw):
        nonlocal n
        n += 1
        return info.case(f"{ed}-{info.name}-adv{n}", state=state, ops=ops, probe=probe, **kw)

    def status(fn, state, variant="legal", **kw):
        want = spec.expected(info, fn, state, variant)
        return lambda r: spec.check_calls(r, want)

    out: dict[str, list] = {}
    out["instance names"] = [
        (info.case(f"{ed}-{info.name}-name{k}", kind="instantiate", name=nm, inst={"provoke": True}),
         (lambda nm: lambda r: ([] if nm == "" and r.get("instantiated") is False else spec.check_calls(
             r, frozenset())) + name_problems(info, r, nm))(nm))
        for k, nm in enumerate(NAMES)]
    out["NULL allowed"] = [
        (case("step", [call(get, "null_vr0", vrs=[])]), status(get, "step", "null_vr0")),
        (case("step", [call(set_, "null_vr0", vrs=[], values=[])]), status(set_, "step", "null_vr0")),
        (case("instantiated", [call(p(info, "FreeInstance"), "null_instance")]),
         lambda r: spec.check_calls(r, frozenset({"void"}))),
    ] + ([
        (info.case(f"3-{info.name}-nolog", kind="instantiate", inst={"logger": False, "provoke": True}),
         lambda r: spec.check_calls(r, frozenset())),
        (info.case(f"3-{info.name}-env", kind="instantiate", inst={"env": 12345, "provoke": True}),
         lambda r: spec.check_calls(r, frozenset())),
        (info.case(f"3-{info.name}-nores", kind="instantiate", inst={"uri": None}),
         lambda r: [r["crash"]] if "crash" in r else []),   # may refuse (NULL) or fail later: not crash
    ] if ed == 3 else [])
    out["NULL not allowed"] = [
        (case("step", [call(get, "null_values", vrs=info.vars["outputs"][:2])]),
         status(get, "step", "null_values")),
        (case("step", [call(set_, "null_values", **spec.call_vrs(info, set_, "step"))]),
         status(set_, "step", "null_values")),
        (case("step", [call(p(info, "GetFMUstate", "GetFMUState"), "null_values")]),
         lambda r: spec.check_calls(r, spec.ERR)),
        (case("step", [call(p(info, "SetFMUstate", "SetFMUState"), "null_values")]),
         lambda r: spec.check_calls(r, spec.ERR)),
        (case("step", [call(p(info, "SerializedFMUstateSize", "SerializedFMUStateSize"), "null_values")]),
         lambda r: spec.check_calls(r, spec.ERR)),
        (case("step", [call(p(info, "DeSerializeFMUstate", "DeserializeFMUState"), "null_values")]),
         lambda r: spec.check_calls(r, spec.ERR)),
    ] + [(case(st, [call(p(info, fn), "null_instance", **({"vrs": info.vars["outputs"][:1]} if "Get" in fn else {}))]),
          lambda r: spec.check_calls(r, spec.ERR))
         for st, fn in [("step", "DoStep"), ("step", f"Get{real}"), ("init", "ExitInitializationMode"),
                        ("step", "Terminate"), ("step", "Reset"), ("instantiated", "EnterInitializationMode"),
                        ("step", "SetDebugLogging")]]
    if ed == 2:
        out["NULL not allowed"] += [
            (info.case(f"2-{info.name}-nofunctions", kind="instantiate", inst={"functions": False}),
             lambda r: [r["crash"]] if "crash" in r else []),
            (info.case(f"2-{info.name}-nologger", kind="instantiate", inst={"logger": False, "provoke": True}),
             lambda r: [r["crash"]] if "crash" in r else []),
            (info.case(f"2-{info.name}-nores", kind="instantiate", inst={"uri": None}),
             lambda r: [r["crash"]] if "crash" in r else []),
        ]
    out["out-of-range value references"] = [
        (case(st, [call(fn, "oob", vrs=[OOB_VR])]), status(fn, st, "oob"))
        for st in ("init", "step") for fn in (get, set_)]
    out["zero-length arrays"] = [
        (case(st, [call(fn, "empty", vrs=[])]), status(fn, st, "empty"))
        for st in ("init", "step") for fn in (get, set_)]
    wrong = [
        (case("step", [call(p(info, "SerializeFMUstate", "SerializeFMUState"), "short_buffer")]),
         lambda r: spec.check_calls(r, spec.ERR)),
    ] + [(case("step", [call(p(info, "DeSerializeFMUstate", "DeserializeFMUState"), v)]),
          lambda r: spec.check_calls(r, spec.ERR)) for v in ("garbage", "short_buffer", "zero")]
    if ed == 3:
        wrong += [(case("step", [call(fn, "wrong_len")]), status(fn, "step", "wrong_len"))
                  for fn in ("fmi3GetContinuousStates", "fmi3GetContinuousStateDerivatives",
                             "fmi3GetNominalsOfContinuousStates", "fmi3SetContinuousStates",
                             "fmi3GetEventIndicators")]
        wrong += [(case("step", [call(get, "short_nvalues", vrs=info.vars["outputs"][:2])]),
                   status(get, "step", "short_nvalues")),
                  (case("step", [call(set_, "short_nvalues", **spec.call_vrs(info, set_, "step"))]),
                   status(set_, "step", "short_nvalues"))]
    else:
        wrong += [(case("step", [call("fmi2GetContinuousStates", "wrong_len")]),
                   status("fmi2GetContinuousStates", "step", "wrong_len"))]
    out["wrong-length buffers"] = wrong
    types = ("Integer", "Boolean", "String") if ed == 2 else ("Int32", "Boolean", "String", "UInt64", "Binary")
    out["typed calls on Float64 variables"] = [
        (case("step", [call(f"fmi{ed}{k}{t}", vrs=info.vars["outputs"][:1] if k == "Get"
                            else [vr for vr, _ in (info.vars["inputs"] or info.vars["params"])[:1]])]),
         status(f"fmi{ed}{k}{t}", "step"))
        for t in types for k in ("Get", "Set")]
    out["strings with %"] = [
        (case("step", [call(f"fmi{ed}SetString", vrs=info.vars["outputs"][:1], string="%s%s%s%s%s%s%s%s%n")]),
         status(f"fmi{ed}SetString", "step")),
        (case("step", [call(f"fmi{ed}SetDebugLogging", "categories", category="%s%s%n%n")]),
         lambda r: spec.check_calls(r, frozenset({"OK", "Error"}))),
    ]
    out["FMU-state memory"] = [
        (case("step", [{"op": "double_free"}]), double_free_problems),
        (case("step", [{"op": "get_state_in_place", "n": 200}]), in_place_problems),
    ]
    return out


def double_free_problems(r) -> list[str]:
    problems = spec.check_calls(r, frozenset(), label="-")
    calls = {c[0]: c for c in r.get("calls", [])}
    if "free1" in calls:
        if calls["free1"][1] != "OK":
            problems.append(f"first free gave {calls['free1'][1]}")
        elif calls["free1"][2] != [True]:
            problems.append("the first free left the host's pointer set (the standard: it returns NULL)")
        if calls.get("free2", [0, "missing"])[1] != "OK":
            problems.append(f"freeing the NULL state gave {calls.get('free2', [0, 'missing'])[1]} (ignored: OK)")
    return problems


#: GetFMUstate into an existing state: at most this many Python objects more per call (a leak of 2 per call
#: is the defect; a fixed-size cache would show as a fraction)
OBJECTS_PER_GET = 0.1


def in_place_problems(r) -> list[str]:
    problems = spec.check_calls(r, frozenset(), label="-")
    calls = {c[0]: c for c in r.get("calls", [])}
    if "objects_per_get" in calls and calls["objects_per_get"][2][0] > OBJECTS_PER_GET:
        problems.append(f"{calls['objects_per_get'][2][0]:.2f} Python objects more per GetFMUstate into an "
                        f"existing state (bound {OBJECTS_PER_GET})")
    if "repeat_status" in calls and calls["repeat_status"][2] != ["OK"]:
        problems.append(f"repeated gets gave {calls['repeat_status'][2]}")
    for lab in ("warm", "get_again", "restore", "newest", "restored"):
        if lab in calls and calls[lab][1] != "OK":
            problems.append(f"{lab} gave {calls[lab][1]}")
    if calls.get("newest", [0, 0, None])[2] != calls.get("restored", [0, 0, None])[2]:
        problems.append("the state got into an existing one does not restore the newest values")
    return problems


def run_classes(fmus, reference, pairs) -> None:
    jobs = []
    for info in pairs:
        for cls, items in classes(info).items():
            for case, checker in items:
                jobs.append((info, cls, case, checker))
    results = runner.run([c for _, _, c, _ in jobs])
    failures = []
    for info, cls, case, checker in jobs:
        r = results[case["id"]]
        problems = checker(r) + spec.log_problems(info, r) + spec.probe_problems(r, reference[(info.edition, info.name)])
        if problems:
            what = case.get("inst") or [{k: (v if len(str(v)) < 60 else str(v)[:57] + "...") for k, v in o.items()}
                                        for o in case.get("ops", [])]
            name = case.get("name")
            failures.append(f"{info.name} FMI {info.edition}.0 [{cls}] {what} in {case.get('state')}"
                            f"{f' name {name[:30]!r}' if 'inst' in case else ''}: " + "; ".join(problems))
    assert not failures, report(failures, len(jobs))


def test_adversarial_sample(fmus, reference):
    rng = random.Random(SEED)
    run_classes(fmus, reference, [fmus[(ed, rng.choice(runner.FMUS))] for ed in (2, 3)])


@pytest.mark.slow
@pytest.mark.parametrize("edition", [2, 3])
@pytest.mark.parametrize("name", runner.FMUS)
def test_adversarial_all(fmus, reference, edition, name):
    run_classes(fmus, reference, [fmus[(edition, name)]])
