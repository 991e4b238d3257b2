"""Every FMI function in every state: instantiated, initialisation mode, step mode, terminated, after an error.

For each of the 18 FMUs, each function of fmi2Functions.h / fmi3Functions.h (Model Exchange and Scheduled
Execution ones included) is called with a careful host's arguments in each state; the status must be the one
:mod:`tests.fmu.conformance.spec` derives from the standard, no call may crash the host or return Fatal, and
afterwards the instance, reset, must give a fresh process's outputs.  Legal Real/Float64 reads must return
the values set.  The fast tier runs a seeded stratified sample (every function at least once per edition,
the states and FMUs rotated); ``-m slow`` runs all of them.
"""
from __future__ import annotations

import random

import pytest

from tests.fmu.conformance import runner, spec
from tests.fmu.conformance.conftest import AFTER_ONE_STEP, EXPORTS, report

SEED = 19


def case_for(info, fn: str, state: str) -> dict:
    op = {"op": "call", "fn": fn, "variant": "legal"}
    if spec.typed(fn):
        op.update(spec.call_vrs(info, fn, state))
    return info.case(f"{info.edition}-{info.name}-{fn}-{state}", state=state, ops=[op],
                     probe=spec.short(fn) != "FreeInstance")


def all_cases(fmus, editions=(2, 3), names=runner.FMUS) -> list[tuple]:
    out = []
    for ed in editions:
        for name in names:
            info = fmus[(ed, name)]
            for fn in spec.functions(ed):
                for state in spec.STATES:
                    out.append((info, fn, state))
    return out


def sample(fmus) -> list[tuple]:
    """Every function once per edition, in a state and an FMU that rotate (seeded)."""
    rng = random.Random(SEED)
    out = []
    for ed in (2, 3):
        fns = spec.functions(ed)
        rng.shuffle(fns)
        for k, fn in enumerate(fns):
            out.append((fmus[(ed, rng.choice(runner.FMUS))], fn, spec.STATES[k % len(spec.STATES)]))
    return out


def check(triples, reference) -> None:
    cases = [case_for(info, fn, state) for info, fn, state in triples]
    results = runner.run(cases)
    failures = []
    for (info, fn, state), case in zip(triples, cases):
        r = results[case["id"]]
        want = spec.expected(info, fn, state)
        problems = spec.check_calls(r, want) + spec.probe_problems(r, reference[(info.edition, info.name)]) + \
            spec.value_problems(info, fn, state, r, AFTER_ONE_STEP.get((info.edition, info.name))) + spec.log_problems(info, r)
        string = next((c for c in r.get("calls", []) if c[0] == "call" and c[1] == "string"), None)
        if string and string[2] != spec.STRINGS[fn]:
            problems.append(f"returned {string[2]!r}, standard: {spec.STRINGS[fn]!r}")
        if problems:
            failures.append(f"{info.name} FMI {info.edition}.0 {fn} in {state}: " + "; ".join(problems))
    assert not failures, report(failures, len(cases))


def test_every_function_once_per_edition(fmus, reference):
    check(sample(fmus), reference)


@pytest.mark.slow
@pytest.mark.parametrize("edition", [2, 3])
@pytest.mark.parametrize("name", runner.FMUS)
def test_every_function_in_every_state(fmus, reference, edition, name):
    check(all_cases(fmus, (edition,), (name,)), reference)


def test_reference_is_a_real_run(reference):
    """The fresh-process outputs exist for all 18 FMUs and are not all zero (a probe that compares zeros with
    zeros would prove nothing)."""
    missing = [k for k, v in reference.items() if v is None]
    assert not missing, f"no fresh-process outputs for {missing}"
    flat = [k for k, v in reference.items() if all(float(x) == 0.0 for x in v)]
    assert not flat, f"outputs all zero after the probe's steps: {flat}"


def test_exports(fmus, reference):
    """FMI 2.0: a co-simulation binary exports every common and co-simulation function of fmi2Functions.h (the
    Model Exchange ones are optional); FMI 3.0: every function of fmi3Functions.h (ours export all 76, the
    unsupported ones answer fmi3Error, see the state tests)."""
    missing = {}
    for (ed, name) in fmus:
        need = [f for f in spec.functions(ed) if not (ed == 2 and spec.short(f) in spec.ME2)]
        lacking = sorted(set(need) - set(EXPORTS.get((ed, name), [])))
        if lacking:
            missing[f"{name} FMI {ed}.0"] = lacking
    assert not missing, f"functions not exported: {missing}"
