"""FMI conformance suite: what a host may do to the 18 FMUs, checked against the FMI 2.0 and 3.0 standards.

How it works
  A bare ctypes host (``driver.py``, a real program) loads an FMU's ``binaries/<platform>/<id>.so`` and
  calls the FMI functions with whatever arguments a case asks for -- NULL, wrong lengths, unknown value
  references, odd instance names -- and prints a JSON line per case.  ``runner.py`` starts it in a child
  process for a batch of cases (two children at a time); if a child dies, the case it was on is run alone
  and gets the signal or exit status and the tail of stderr, and the cases after it run in a new batch.  So a
  crash is one failing case, not a dead test run.  ``spec.py`` holds what the standards say each call must
  return in each state (instantiated, initialisation mode, step mode, terminated, after an error), with the
  sections quoted; the tests compare with it, never with what our code does.

Tests
  ``states_test``       every function of fmi2Functions.h / fmi3Functions.h in every state (exports too);
  ``adversarial_test``  instance names and strings with ``%``, non-ASCII, empty, 10,000 characters; NULL
                        where allowed and where not; unknown value references; zero-length and wrong-length
                        arrays; typed calls on Float64 variables; FreeFMUstate twice, GetFMUstate in place;
  ``results_test``      successful calls give the right results: outputs in initialisation mode, parameters
                        read back, a state round trip (the control) and one across a reset with other
                        parameters (the state keeps its own);
  ``fuzz_test``         seeded random legal call sequences replayed in a fresh process, peak RSS bounded,
                        and resident memory per reload from a new folder.
  After every case the instance is reset, initialised and stepped; its outputs must equal a fresh process's.

Tiers
  The default run (``pytest tests/fmu/conformance``) takes a seeded, stratified sample: every FMI function once
  per edition (FMU and state rotated), every adversarial class on one FMU per edition, the result checks on
  all 18 FMUs, a 120-operation fuzz script and 20 reloads (and 20 from one folder, the control) on one FMU
  per edition: about 40 s on 2 cores with today's crashes (each costs a new child), less without them.
  ``pytest -m slow tests/fmu/conformance`` runs everything: each function in each state on each FMU (5,355
  cases), every adversarial class on all 18 FMUs, 500-operation scripts and 50 reloads on all 18 (about
  10 min with today's crashes).
  Seeds are fixed (``SEED`` in each test file), so a failure reproduces.
"""
