"""Random legal call sequences and memory: every read equals a fresh process's, and memory stays bounded.

* :func:`test_random_legal_sequences`: a seeded script (:mod:`tests.fmu.conformance.fuzz`) of steps, input
  changes, reads, FMU-state get/set/serialise/deserialise/free, resets, re-instantiation and reloading from
  a new extraction folder runs in one child; every read's logical history is replayed on a fresh instance in
  another child, and the outputs must be equal.  The replay runs with the guard's exchange block off
  (``HYDROSERVO_EXCHANGE=0``: every value through a call into Python, as before the block), so every read
  also checks the block's inputs, outputs and synchronisation against the plain calls.  All calls must return OK.  Peak RSS (VmHWM) may grow by at
  most :data:`PEAK_GROWTH_KB` from the end of the first tenth of the script to its end.
* :func:`test_reloading_from_new_folders_does_not_grow`: load an FMU from a new folder again and again, as
  ``fmpy.simulate_fmu`` does; the resident memory (VmRSS after each load) may grow by at most
  :data:`PER_LOAD_KB` per load (the issue's target), as the median of the per-load increments (a leak shows
  in every load; the allocator's occasional jump of a few hundred kB does not count) and as the total growth
  with :data:`JUMP_SLACK_KB` for such jumps; the first :data:`WARMUP` loads are not counted.
Fast tier: one FMU per edition (seeded choice), a short script; ``-m slow``: all 18, longer scripts.
"""
from __future__ import annotations

import random

import pytest

from tests.fmu.conformance import fuzz, runner, spec
from tests.fmu.conformance.conftest import report

SEED = 2026
#: peak RSS growth allowed over a script, after its first tenth [kB]: a sanity bound against gross leaks
#: (20 kB per operation would break it); measured on the code of issue 19, with its ~360 kB per reload,
#: +0.35 to +5.9 MB over 500 operations (Cylinder the most), +0.5 to +1.6 MB over 120.  The precise memory
#: check is the reload test below.
PEAK_GROWTH_KB = 8192
#: resident memory growth allowed per load from a new folder [kB], and loads not counted at the start
PER_LOAD_KB, WARMUP, JUMP_SLACK_KB = 20.0, 5, 2048
#: the replay's environment: the guard forwards every call (components/native/guard_common.h)
REPLAY_ENV = {"HYDROSERVO_EXCHANGE": "0"}


def fuzz_case(info, seed: int, n_ops: int) -> dict:
    return info.case(f"fuzz-{info.edition}-{info.name}-{seed}", kind="fuzz",
                     script=fuzz.script(seed, n_ops, bool(info.vars["inputs"])),
                     param_sets=[info.param_set(False), info.param_set(True)])


def check_fuzz(infos, n_ops: int) -> list[str]:
    cases = [fuzz_case(info, SEED + k, n_ops) for k, info in enumerate(infos)]
    played = runner.run(cases)
    replays = []
    for info, case in zip(infos, cases):
        histories = [hist for hist, _ in played[case["id"]].get("reads", [])]
        replays.append(info.case(f"replay-{case['id']}", kind="replay", histories=histories,
                                 param_sets=case["param_sets"]))
    replayed = runner.run(replays, env=REPLAY_ENV)
    failures, measured = [], []
    for info, case, rcase in zip(infos, cases, replays):
        r, rr = played[case["id"]], replayed[rcase["id"]]
        where = f"{info.name} FMI {info.edition}.0 seed {SEED + infos.index(info)}"
        problems = [f"script: {p}" for p in spec.check_calls(r, frozenset(), label="-")]
        problems += [f"replay: {p}" for p in spec.check_calls(rr, frozenset(), label="-")]
        problems += [f"{lab} gave {st}" for lab, st, _ in r.get("calls", [])[:5]]     # only non-OK are kept
        reads = r.get("reads", [])
        for k, ((hist, got), want) in enumerate(zip(reads, rr.get("replayed", []))):
            if got is None or want is None:
                problems.append(f"read {k} after {len(hist) - 1} events ({hist[-3:]}) failed "
                                f"{'in the script' if got is None else 'in the replay'}")
                break
            if not spec.same(got, want):
                problems.append(f"read {k} after {len(hist) - 1} events ({hist[-3:]}) differs from a fresh "
                                f"process: {got[:3]} vs {want[:3]}")
                break
        if "rss_end_kb" in r:
            growth = r["rss_end_kb"] - r["rss_warm_kb"]
            measured.append(f"{where}: peak RSS {r['rss_warm_kb']} -> {r['rss_end_kb']} kB (+{growth})")
            if growth > PEAK_GROWTH_KB:
                problems.append(f"peak RSS grew by {growth} kB over the script (bound {PEAK_GROWTH_KB})")
        if problems:
            failures.append(f"{where}: " + "; ".join(problems[:6]))
    print("\n".join(measured))
    return failures


def test_random_legal_sequences(fmus):
    rng = random.Random(SEED)
    infos = [fmus[(ed, rng.choice(runner.FMUS))] for ed in (2, 3)]
    failures = check_fuzz(infos, 120)
    assert not failures, report(failures, len(infos))


@pytest.mark.slow
def test_random_legal_sequences_all(fmus):
    infos = list(fmus.values())
    failures = check_fuzz(infos, 500)
    assert not failures, report(failures, len(infos))


def check_reload(infos, loads: int) -> list[str]:
    """Reload each FMU ``loads`` times from new folders, and (the control, which shows the measurement's own
    noise) as many times from its one folder."""
    cases = [info.case(f"reload-{info.edition}-{info.name}-{same}", kind="reload", loads=loads, same_folder=same)
             for info in infos for same in (False, True)]
    results = runner.run(cases)   # VmRSS is per process: two children side by side do not disturb it
    failures = []
    for info, case in zip([i for i in infos for _ in (0, 1)], cases):
        r = results[case["id"]]
        problems = spec.check_calls(r, frozenset(), label="-")
        calls = r.get("calls", [])
        problems += [f"{lab} gave {st}" for lab, st, _ in calls if st != "OK"][:3]
        first = next((v for lab, st, v in calls if lab == "outputs"), None)
        again = [v for lab, st, v in calls if lab == "outputs_again"]
        if first is None or any(not spec.same(first, v) for v in again):
            problems.append("a reloaded FMU gives other outputs than the first load")
        rss = r.get("rss_kb", [])
        if len(rss) > WARMUP + 1:
            n = len(rss) - 1 - WARMUP
            steps = sorted(b - a for a, b in zip(rss[WARMUP:], rss[WARMUP + 1:]))
            median, total = steps[n // 2], rss[-1] - rss[WARMUP]
            print(f"{info.name} FMI {info.edition}.0{' (same folder)' if case['same_folder'] else ''}: "
                  f"{total / n:+.1f} kB per load on average, median "
                  f"{median:+d} kB, over {n} loads (RSS {rss[WARMUP]} -> {rss[-1]} kB)")
            if median > PER_LOAD_KB or total > PER_LOAD_KB * n + JUMP_SLACK_KB:
                problems.append(f"{total / n:.0f} kB more resident memory per load from a new folder, median "
                                f"{median} kB (bound {PER_LOAD_KB:.0f} kB)")
        if problems:
            failures.append(f"{info.name} FMI {info.edition}.0{' from its one folder' if case['same_folder'] else ''}"
                            f": " + "; ".join(problems))
    return failures


def test_reloading_from_new_folders_does_not_grow(fmus):
    rng = random.Random(SEED)
    infos = [fmus[(ed, rng.choice(runner.FMUS))] for ed in (2, 3)]
    failures = check_reload(infos, 20)
    assert not failures, report(failures, 2 * len(infos))


@pytest.mark.slow
def test_reloading_from_new_folders_does_not_grow_all(fmus):
    failures = check_reload(list(fmus.values()), 50)
    assert not failures, report(failures, 2 * len(fmus))
