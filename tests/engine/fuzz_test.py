"""Fuzz: random and extreme values for every scenario setting and every FMU parameter of every scenario.

Each case runs the CLI in this process (so an escaping exception, a numerical warning or a crashed host
shows at once) and must end with exit status 0 (ran), 1 (an FMU refused or failed: one-line message,
CSV kept) or 2 (refused before running: one line), within 30 s (a hang guard, not a speed check).
The fast tier runs a fixed random sample of the cases; ``-m slow`` runs all of them.
"""
from __future__ import annotations

import random
import signal
import warnings

import pytest

from scenarios.tools import cli
from scenarios.catalogue import load_scenario, scenario_names, settable

VALUES = ["0", "-1", "1e30", "-1e30", "nan", "inf", "-inf", "x" * 300, "1e-300", "-0"]
STOP = "0.003"


def fmu_parameters(scenario: str, fmu_dir) -> list[str]:
    from fmpy import read_model_description

    names = []
    for comp in load_scenario(scenario).system.components:
        md = read_model_description(str(fmu_dir / f"{comp.fmu}.fmu"), validate=False)
        names += [f"{comp.name}.{v.name}" for v in md.modelVariables if v.causality == "parameter"]
    return names


def all_cases(fmu_dir) -> list[tuple[str, str, str]]:
    cases = []
    for scenario in scenario_names():
        keys = [row[0] for row in settable(load_scenario(scenario))] + fmu_parameters(scenario, fmu_dir)
        cases += [(scenario, key, value) for key in keys for value in VALUES]
    return cases


class Hang(Exception):
    pass


def _alarm(signum, frame):
    raise Hang("a fuzz case ran for more than 30 s")


def run_case(scenario: str, key: str, value: str, out, capsys, fmu_dir) -> tuple[int, str]:
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(30)
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            code = cli.main(["run", scenario, "--quiet", "--out", str(out), "--fmus", str(fmu_dir),
                             "--set", f"stop_time={STOP}",
                             "--set", f"{key}={value}"])
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
    err = capsys.readouterr().err
    numeric = [w for w in caught if issubclass(w.category, RuntimeWarning)]
    assert not numeric, f"{scenario} {key}={value}: stray warnings {[str(w.message) for w in numeric]}"
    return code, err


def check(scenario, key, value, tmp_path, capsys, fmu_dir):
    code, err = run_case(scenario, key, value, tmp_path, capsys, fmu_dir)
    assert code in (0, 1, 2), (scenario, key, value, code, err)
    assert "Traceback" not in err and "internal error" not in err, (scenario, key, value, err)
    if code:
        lines = [line for line in err.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: "), (scenario, key, value, err)


@pytest.fixture(scope="module")
def cases(fmu_dir):
    return all_cases(fmu_dir)




def edition(fmu_dir, fmi):
    return fmu_dir / "fmi3" if fmi == 3 else fmu_dir


def test_fuzz_sample(cases, tmp_path, capsys, fmu_dir, fmi):
    assert len(cases) > 1000
    for scenario, key, value in random.Random(20261214).sample(cases, 60):
        check(scenario, key, value, tmp_path, capsys, edition(fmu_dir, fmi))


@pytest.mark.slow
def test_fuzz_every_case(cases, tmp_path, capsys, fmu_dir, fmi):
    for scenario, key, value in cases:
        check(scenario, key, value, tmp_path, capsys, edition(fmu_dir, fmi))
