"""Session fixtures of the conformance suite: the FMUs described and extracted once, the fresh-process
reference outputs, and a helper that runs cases and collects the problems."""
from __future__ import annotations

import pytest

from tests.fmu.conformance import runner


@pytest.fixture(scope="session")
def fmus(fmu_dir, tmp_path_factory):
    """{(edition, model identifier): FMUInfo} of the 18 FMUs, each extracted once."""
    return runner.describe_all(fmu_dir, tmp_path_factory.mktemp("conformance"))


#: {(edition, name): the FMI functions the binary exports}, filled by the reference fixture's child
EXPORTS: dict = {}
#: {(edition, name): a fresh instance's outputs after its first step}, filled by the reference fixture
AFTER_ONE_STEP: dict = {}


@pytest.fixture(scope="session")
def reference(fmus):
    """{(edition, name): outputs} of a fresh instance (the first of its FMU in a new process), initialised
    and stepped as every case's probe is."""
    cases = [info.case(f"fresh-{ed}-{name}", kind="fresh") for (ed, name), info in fmus.items()]
    results = runner.run(cases)
    out = {}
    for (ed, name), info in fmus.items():
        r = results[f"fresh-{ed}-{name}"]
        EXPORTS[(ed, name)] = r.get("exports", [])
        calls = {lab: (st, v) for lab, st, v in r.get("calls", [])}
        st, values = calls.get("probe:outputs", ("missing", None))
        out[(ed, name)] = values if st == "OK" else None
        st, values = calls.get("probe:outputs1", ("missing", None))
        AFTER_ONE_STEP[(ed, name)] = values if st == "OK" else None
    return out


def report(failures: list[str], total: int) -> str:
    head = f"{len(failures)} of {total} cases not as the standard says:\n"
    return head + "\n".join(failures[:60]) + ("\n..." if len(failures) > 60 else "")
