"""Where a call succeeds, its result must be the right one: equal to a fresh process's for the same sequence.

* Outputs read in initialisation mode equal the outputs right after leaving it (FMI 2.0 footnote 2 of the
  state table and FMI 3.0 section 2.3.3 allow getting outputs in initialisation mode: f_init computes them
  from the parameters and inputs set so far; leaving the mode computes nothing new before the first step).
* Parameters read back, in initialisation mode, after it and after steps, what the host set.
* A state saved, then restored (raw, or serialised and deserialised) continues exactly as the uninterrupted
  run (the control), also into an instance that was reset and initialised with *other* parameters in
  between: a state carries everything that shapes the next step, and its parameters read back as its own.
* (The outputs after every case's probe equal a fresh process's: see the reference fixture.)
All 18 FMUs in every tier; all cases of this file run in one batch (a module fixture), a few seconds.
"""
from __future__ import annotations

import pytest

from tests.fmu.conformance import runner, spec
from tests.fmu.conformance.conftest import report

#: steps after the state is saved: 8 ms, past the 5 ms sample of StateFeedbackController
RT_STEPS = 8


def _calls(r) -> dict:
    return {c[0]: c for c in r.get("calls", [])}


def _status(calls, *labels) -> list[str]:
    return [f"{lab} gave {calls[lab][1]}" for lab in labels if lab in calls and calls[lab][1] != "OK"] + \
        [f"{lab} was not reached" for lab in labels if lab not in calls]


# ---- the cases: make(info) -> [(case, check)], check(info, result) -> problems -----------------------------
def init_outputs(info):
    case = info.case(f"init-out-{info.edition}-{info.name}", state="init", ops=[
        {"op": "get", "label": "in_init"}, {"op": "simple", "fn": "ExitInitializationMode", "label": "exit"},
        {"op": "get", "label": "after_exit"}])

    def check(info, r):
        c = _calls(r)
        bad = _status(c, "in_init", "exit", "after_exit")
        if bad:
            return bad
        diff = [f"{info.names[vr]} {a} in init, {b} after exit"
                for vr, a, b in zip(info.vars["outputs"], c["in_init"][2], c["after_exit"][2])
                if not spec.same([a], [b])]
        return [", ".join(diff[:4])] if diff else []
    return [(case, check)]


def params_read_back(info):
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
    return [(case, check)]


def round_trips(other_params: bool):
    def make(info):
        alt = info.param_set(alt=True) if other_params else None
        out = []
        for via in ("raw", "serial"):
            case = info.case(f"rt-{via}-{other_params}-{info.edition}-{info.name}", state="step", ops=[
                {"op": "roundtrip", "via": via, "steps": RT_STEPS, "set_params": alt}])
            out.append((case, (lambda via: lambda info, r: check(info, r, via))(via)))
        return out

    def check(info, r, via):
        c = _calls(r)
        bad = [f"{lab} gave {st}" for lab, st, _ in r.get("calls", []) if lab.startswith("rt:") and st != "OK"]
        bad += _status(c, "first", "again", "again_params")
        if bad:
            return [f"{via}: " + ", ".join(bad[:4])]
        if not spec.same(c["first"][2], c["again"][2]):
            diff = [f"{info.names[vr]} {a} vs {b}" for vr, a, b in
                    zip(info.vars["outputs"], c["first"][2], c["again"][2]) if not spec.same([a], [b])]
            bad.append(f"{via}: after restoring the state{' (saved with other parameters)' if other_params else ''}"
                       " the outputs differ from the uninterrupted run: " + ", ".join(diff[:3]))
        wrong = [f"{info.names[vr]} = {got}, state's {want!r}"
                 for (vr, want), got in zip(info.vars["params"], c["again_params"][2]) if float(got) != want]
        if wrong:
            bad.append(f"{via}: parameters after restoring: " + ", ".join(wrong[:3]))
        return bad
    return make


MAKERS = {"init_outputs": init_outputs, "params": params_read_back, "round_trip": round_trips(False),
          "other_params": round_trips(True)}


@pytest.fixture(scope="module")
def outcomes(fmus):
    """{test: [(info, check, result)]}: every case of this file, run in one batch."""
    jobs = [(key, info, case, check) for key, make in MAKERS.items() for info in fmus.values()
            for case, check in make(info)]
    results = runner.run([case for _, _, case, _ in jobs])
    out: dict[str, list] = {key: [] for key in MAKERS}
    for key, info, case, check in jobs:
        out[key].append((info, check, results[case["id"]]))
    return out


def _verdict(items) -> None:
    failures = []
    for info, check, r in items:
        problems = spec.check_calls(r, frozenset(), label="-") + check(info, r)
        if problems:
            failures.append(f"{info.name} FMI {info.edition}.0: " + "; ".join(problems))
    assert not failures, report(failures, len(items))


def test_outputs_in_initialisation_mode_equal_outputs_after_exit(outcomes):
    _verdict(outcomes["init_outputs"])


def test_parameters_read_back_as_set(outcomes):
    _verdict(outcomes["params"])


def test_state_round_trip(outcomes):
    """The control of the test below: the same save, step, restore, step again, with no reset in between."""
    _verdict(outcomes["round_trip"])


def test_restored_state_brings_its_own_parameters(outcomes):
    _verdict(outcomes["other_params"])
