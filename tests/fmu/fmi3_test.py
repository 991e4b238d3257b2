"""The FMI 3.0 editions (fmus/fmi3): the same declarations and results as FMI 2.0, the same error contract,
the same host patterns (several instances, reset, thousands of instantiations, extraction folders deleted).
State save/restore, bad parameters, non-finite inputs and restoring after an error run on both editions
in fmus_test.py."""
from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from components.adapters import FMU_NAMES

from .fmu_inputs import INPUTS
from .slaves import initialise, open_slave

HOSTS = Path(__file__).parent / "hosts"


def host_env() -> dict:
    """The environment of a host script: the repository importable, as for ``python -c`` from its root."""
    import os

    root = str(Path(__file__).resolve().parents[2])
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))
SIGNAL_SOURCE_START = {"kind": 3.0, "amplitude": 2.0, "frequency": 5.0}   # a sine: y moves


@pytest.fixture(scope="session")
def fmu3_dir(fmu_dir):
    return fmu_dir / "fmi3"


def _start(name):
    return dict(INPUTS[name]) if name != "SignalSource" else dict(SIGNAL_SOURCE_START)


_slave = open_slave
_init = initialise


@pytest.mark.parametrize("name", FMU_NAMES)
def test_validates_with_units_limits_and_structure(fmu3_dir, name):
    path = fmu3_dir / f"{name}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    assert md.fmiVersion == "3.0"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate   # FMPy's spelling
    units = {u.name: u for u in md.unitDefinitions}
    independent = [v for v in md.modelVariables if v.causality == "independent"]
    assert len(independent) == 1 and independent[0].valueReference == 0 and independent[0].unit == "s"
    for v in md.modelVariables:
        assert v.type == "Float64" and v.description, f"{name}.{v.name}"
        if v.unit:
            assert v.unit in units
        if v.causality in ("parameter", "input"):
            assert v.start is not None, f"{name}.{v.name} has no start value"
    if "Pa" in units:
        pa = units["Pa"].baseUnit
        assert (pa.kg, pa.m, pa.s) == (1, -1, -2)
    outputs = md.outputs
    assert outputs and all(u.dependencies == [] for u in outputs)     # no direct feedthrough
    assert {u.variable.name for u in md.initialUnknowns} == {u.variable.name for u in outputs}


@pytest.mark.parametrize("name", FMU_NAMES)
def test_both_editions_come_from_one_declaration(fmu_dir, fmu3_dir, name):
    """Every variable of the FMI 2.0 FMU is in the FMI 3.0 one with the same causality, unit, limits,
    start value and description (the FMI 3.0 edition adds only its independent variable)."""
    def table(path):
        md = read_model_description(str(path))
        return {v.name: (v.causality, v.variability, v.unit, v.min, v.max, v.start, v.description)
                for v in md.modelVariables if v.causality != "independent"}
    two, three = table(fmu_dir / f"{name}.fmu"), table(fmu3_dir / f"{name}.fmu")
    assert two == three
    assert any(u is not None for (_, _, u, *_) in three.values())


@pytest.mark.parametrize("name", FMU_NAMES)
def test_simulate_fmu_gives_the_fmi2_result(fmu_dir, fmu3_dir, name):
    kw = dict(stop_time=0.02, step_size=1e-3, start_values=_start(name))
    two = fmpy.simulate_fmu(str(fmu_dir / f"{name}.fmu"), **kw)
    three = fmpy.simulate_fmu(str(fmu3_dir / f"{name}.fmu"), **kw)
    assert two.dtype.names == three.dtype.names
    for col in two.dtype.names:
        np.testing.assert_allclose(three[col], two[col], rtol=1e-12, atol=0, err_msg=col)
    assert any(np.any(two[c] != 0) for c in two.dtype.names[1:])       # the inputs reached the outputs


def run_python(code: "str | Path", *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    command = [str(code)] if isinstance(code, Path) else ["-c", textwrap.dedent(code)]
    return subprocess.run([sys.executable, *command, *args], capture_output=True, text=True, env=host_env(),
                          timeout=timeout)


HOST_PATTERNS = HOSTS / "fmi3_cycles.py"   # a host script run in a fresh process


def test_cycles_and_a_failed_instance_in_one_process(fmu3_dir):
    """In a fresh process: 2,000 instantiate/free cycles (no growth of peak RSS or sys.path), a failed
    instance freed, and the process exits with its own code.  (simulate_fmu again and again and reset
    against a fresh instance run on both editions in host_patterns_test.py.)"""
    out = run_python(HOST_PATTERNS, str(fmu3_dir), "2000")
    assert out.returncode == 3, out.stderr[-3000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["cycles"]["path_growth"] == 0, report["cycles"]
    assert report["cycles"]["rss_kb"] < 1024, report["cycles"]
    assert report["failed_status"] == 3


@pytest.mark.parametrize("name, over", [("velocity_step", dict(stop_time=0.05)),
                                        ("force_step", dict(stop_time=0.05))])
def test_the_runner_gives_the_same_result_on_both_editions(fmu_dir, fmu3_dir, name, over):
    from scenarios.run import run

    two, three = run(name, fmu_dir, **over), run(name, fmu3_dir, **over)
    assert two.error is None and three.error is None
    for col in two.signals.dtype.names:
        np.testing.assert_allclose(three[col], two[col], rtol=1e-12, atol=0, err_msg=col)


@pytest.mark.slow
def test_every_scenario_gives_the_same_result_on_both_editions(fmu_dir, fmu3_dir):
    from scenarios.catalogue import scenario_names
    from scenarios.run import run

    for name in scenario_names():
        two, three = run(name, fmu_dir), run(name, fmu3_dir)
        assert two.error is None and three.error is None, name
        for col in two.signals.dtype.names:
            np.testing.assert_allclose(three[col], two[col], rtol=1e-12, atol=0, err_msg=f"{name} {col}")


@pytest.mark.slow
def test_ten_thousand_cycles(fmu3_dir):
    out = run_python(HOST_PATTERNS, str(fmu3_dir), "10000", timeout=1800)
    assert out.returncode == 3, out.stderr[-3000:]
    cycles = json.loads(out.stdout.strip().splitlines()[-1])["cycles"]
    print("FMI 3.0 Servovalve, 10,000 instantiate/free cycles:", cycles)
    assert cycles["path_growth"] == 0 and cycles["rss_kb"] < 5 * 1024, cycles


PLAIN_SLAVE = (HOSTS / "plain_fmi3_slave.py").read_text()   # the source of a plain pythonfmu3 FMU

PLAIN_HOST = HOSTS / "plain_pythonfmu3.py"   # a host script run in a fresh process


@pytest.mark.slow
def test_plain_pythonfmu3_still_needs_the_guard(tmp_path):
    """The measurement behind fmi3_guard.c, kept as a canary: a plain pythonfmu3 FMU whose do_step raises,
    stepped again and freed, kills its host.  If this starts to pass through with exit code 3, pythonfmu3 has
    fixed its double release: revisit the guard and the README's "Error contract, measured"."""
    from pythonfmu3.builder import FmuBuilder

    script = tmp_path / "Plain.py"
    script.write_text(PLAIN_SLAVE)
    fmu = FmuBuilder.build_FMU(script, dest=tmp_path)
    out = run_python(PLAIN_HOST, str(fmu), timeout=120)
    assert out.returncode != 3, "pythonfmu3 no longer crashes its host after an exception: revisit fmi3_guard.c"
    assert out.returncode < 0 or out.returncode > 128, (out.returncode, out.stderr[-2000:])


GUARD_EDGES = HOSTS / "fmi3_guard_edges.py"   # a host script run in a fresh process


def test_guard_edges(fmu3_dir):
    """What pythonfmu3 leaves unimplemented is fmi3Error (not an abort of the host); a state freed twice is
    harmless; debug-logging categories do not hide an error; a failed cylinder given a gear motor's state
    refuses it with fmi3Error (not fatal, not half-applied) and a reset brings it back."""
    out = run_python(GUARD_EDGES, str(fmu3_dir))
    assert out.returncode == 3, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["float32_empty"] == 0   # an empty list is a legal call: nothing to get
    assert r["float32"] == 3 and r["after_float32_x_v"] > 0 and r["freed_twice"]
    assert r["categories_exit"] == 3
    assert r["nan_step"] == 3 and r["foreign_state"] == 3 and r["reset_after"] == 0, r
