"""Where a call succeeds, its result must be the right one: equal to a fresh process's for the same sequence.

* Outputs read in initialisation mode equal the outputs right after leaving it (FMI 2.0 note 2 and FMI 3.0
  section 2.3.3 allow getting outputs in initialisation mode: they are computed by f_init from the
  parameters and inputs set so far; exiting computes nothing new before the first step).
* Parameters read back after initialisation and after steps what the host set.
* A state restored (raw, or serialised and deserialised) into an instance that was since reset and
  initialised with *other* parameters continues exactly as the instance that saved it: the same outputs as
  the uninterrupted run, and its parameters read back as the state's.
* The outputs after the probe's steps equal a fresh process's (all 18 FMUs; the reference fixture).
All 18 FMUs in every tier (one batch, a few seconds).
"""
from __future__ import annotations

from tests.conformance import runner, spec
from tests.conformance.conftest import report


def _calls(r) -> dict:
    return {c[0]: c for c in r.get("calls", [])}


def _run(fmus, make):
    jobs = [(info, *make(info)) for info in fmus.values()]
    results = runner.run([case for _, case, _ in jobs])
    failures = []
    for info, case, check in jobs:
        r = results[case["id"]]
        problems = spec.check_calls(r, frozenset(), label="-") + check(info, r)
        if problems:
            failures.append(f"{info.name} FMI {info.edition}.0: " + "; ".join(problems))
    assert not failures, report(failures, len(jobs))


def _status(calls, *labels) -> list[str]:
    return [f"{lab} gave {calls[lab][1]}" for lab in labels if lab in calls and calls[lab][1] != "OK"] + \
        [f"{lab} was not reached" for lab in labels if lab not in calls]


def test_outputs_in_initialisation_mode_equal_outputs_after_exit(fmus):
    def make(info):
        case = info.case(f"init-out-{info.edition}-{info.name}", state="init", ops=[
            {"op": "get", "label": "in_init"}, {"op": "simple", "fn": "ExitInitializationMode", "label": "exit"},
            {"op": "get", "label": "after_exit"}])

        def check(info, r):
            c = _calls(r)
            bad = _status(c, "in_init", "exit", "after_exit")
            if bad:
                return bad
            diff = [f"{info.names[vr]} {a} in init, {b} after exit"
                    for vr, a, b in zip(info.vars["outputs"], c["in_init"][2], c["after_exit"][2]) if not spec.same([a], [b])]
            return [", ".join(diff[:4])] if diff else []
        return case, check
    _run(fmus, make)


def test_parameters_read_back_as_set(fmus):
    def make(info):
        vrs = [vr for vr, _ in info.vars["params"]]
        case = info.case(f"params-{info.edition}-{info.name}", state="init", ops=[
            {"op": "get", "label": "in_init", "vrs": vrs},
            {"op": "simple", "fn": "ExitInitializationMode", "label": "exit"},
            {"op": "get", "label": "after_exit", "vrs": vrs}, {"op": "step", "n": 2},
            {"op": "get", "label": "after_steps", "vrs": vrs}])

        def check(info, r):
            c = _calls(r)
            bad = _status(c, "in_init", "exit", "after_exit", "after_steps")
            for lab in ("in_init", "after_exit", "after_steps"):
                if lab in c and c[lab][1] == "OK":
                    bad += [f"{lab}: {info.names[vr]} = {got}, set {want!r}"
                            for (vr, want), got in zip(info.vars["params"], c[lab][2]) if float(got) != want]
            return bad[:6]
        return case, check
    _run(fmus, make)


def _roundtrip(fmus, via):
    def make(info):
        alt = info.param_set(alt=True)
        case = info.case(f"rt-{via}-{info.edition}-{info.name}", state="step", ops=[
            {"op": "roundtrip", "via": via, "steps": 3, "set_params": alt}])

        def check(info, r):
            c = _calls(r)
            bad = [f"{lab} gave {st}" for lab, st, _ in r.get("calls", []) if lab.startswith("rt:") and st != "OK"]
            bad += _status(c, "first", "again", "again_params")
            if bad:
                return bad[:4]
            if not spec.same(c["first"][2], c["again"][2]):
                diff = [f"{info.names[vr]} {a} vs {b}" for vr, a, b in
                        zip(info.vars["outputs"], c["first"][2], c["again"][2]) if not spec.same([a], [b])]
                bad.append("after restoring the state (saved with other parameters) the outputs differ from the "
                           "uninterrupted run: " + ", ".join(diff[:3]))
            wrong = [f"{info.names[vr]} = {got}, state's {want!r}"
                     for (vr, want), got in zip(info.vars["params"], c["again_params"][2]) if float(got) != want]
            if wrong:
                bad.append("parameters after restoring: " + ", ".join(wrong[:3]))
            return bad
        return case, check
    _run(fmus, make)


def test_restored_state_brings_its_own_parameters(fmus):
    _roundtrip(fmus, "raw")


def test_deserialised_state_brings_its_own_parameters(fmus):
    _roundtrip(fmus, "serial")
