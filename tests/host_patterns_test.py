"""The FMUs in the call patterns of other hosts, each in a fresh process.

* ``fmpy.simulate_fmu`` again and again in one process (it extracts each FMU to a new folder and
  deletes the folder after the call), on every FMU and on all of them in turn;
* two builds of one FMU that differ only in a bundled default, in one process, in either order,
  also after the host imported the project's own ``components``;
* thousands of instantiate/setup/terminate/free cycles (peak RSS);
* fmi2Reset against a fresh instance, on every FMU.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap

import pytest

from components.adapters import FMU_NAMES

from .fmu_inputs import INPUTS

SIGNAL_SOURCE_START = {"kind": 3.0, "amplitude": 2.0, "frequency": 5.0}   # a sine: y moves


def run_python(code: str, *args: str, timeout: float = 600) -> str:
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code), *args], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


SIMULATE_LOOP = """
import json, sys, fmpy, numpy as np
d, inputs, source = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
def sim(name):
    start = dict(inputs[name]) if name != "SignalSource" else dict(source)
    r = fmpy.simulate_fmu(f"{d}/{name}.fmu", stop_time=0.02, step_size=1e-3, start_values=start)
    return r
first, report = {}, {}
for name in inputs:                      # three times in a row on each FMU
    runs = [sim(name) for _ in range(3)]
    first[name] = runs[0]
    report[name] = dict(same=all(np.array_equal(r, runs[0]) for r in runs),
                        moved=bool(any(np.any(runs[0][n] != 0) for n in runs[0].dtype.names[1:])))
for name in inputs:                      # then all nine in turn
    report[name]["same_in_turn"] = bool(np.array_equal(sim(name), first[name]))
print(json.dumps(report))
"""


def assert_every_fmu(script: str, fmu_dir, **expected: bool) -> None:
    """Run ``script`` on all nine FMUs in a fresh process; each FMU's report must be ``expected``."""
    report = json.loads(run_python(script, str(fmu_dir), json.dumps(INPUTS), json.dumps(SIGNAL_SOURCE_START)))
    assert set(report) == set(FMU_NAMES)
    for name, r in report.items():
        assert r == expected, (name, r)


EDITIONS = pytest.mark.parametrize("fmi", [2, 3], ids=["fmi2", "fmi3"])


def edition(fmu_dir, fmi):
    return fmu_dir / "fmi3" if fmi == 3 else fmu_dir


@EDITIONS
def test_simulate_fmu_again_and_again_in_one_process(fmu_dir, fmi):
    assert_every_fmu(SIMULATE_LOOP, edition(fmu_dir, fmi), same=True, moved=True, same_in_turn=True)


TWO_BUILDS = """
import sys, fmpy, numpy as np
first, second, import_first = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
if import_first:
    import components.servovalve                      # the host holds the project's own package
for path in (first, second, first):
    r = fmpy.simulate_fmu(path, stop_time=0.3, step_size=1e-3, output_interval=0.1,
                          start_values={"u": 2.0, "p_L": 1e6})
    print(path, float(r["x_v"][-1]))
"""


@pytest.fixture(scope="module")
def second_build(fmu_dir, tmp_path_factory):
    """Servovalve built from a copy of the project whose kim1992.toml says tau_v = 0.05 s instead of 0.24 s."""
    import build_fmus
    src = tmp_path_factory.mktemp("other_build")
    shutil.copytree(build_fmus.ROOT / "components", src / "components",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(build_fmus.ROOT / "build_fmus.py", src / "build_fmus.py")
    toml = src / "components" / "params" / "kim1992.toml"
    text = toml.read_text()
    assert "time_constant       = { value = 0.24," in text
    toml.write_text(text.replace("time_constant       = { value = 0.24,", "time_constant       = { value = 0.05,"))
    subprocess.run([sys.executable, str(src / "build_fmus.py"), "--dest", str(src / "fmus"), "--quiet",
                    "Servovalve"], check=True, cwd=src, timeout=300)
    return src / "fmus" / "Servovalve.fmu"


@pytest.mark.parametrize("order", ["paper_first", "other_first"])
@pytest.mark.parametrize("import_first", [False, True], ids=["clean_host", "host_imported_components"])
def test_two_builds_in_one_process_each_run_their_own_data(fmu_dir, second_build, order, import_first):
    import math
    paper = fmu_dir / "Servovalve.fmu"
    a, b = (paper, second_build) if order == "paper_first" else (second_build, paper)
    lines = run_python(TWO_BUILDS, str(a), str(b), "1" if import_first else "0").split()
    got = {}
    for path, value in zip(lines[::2], lines[1::2]):
        got.setdefault(path, []).append(float(value))
    # first-order spool behind the VCCS: x_v = K_i u (1 - exp(-t/tau_v)), each build with its own tau_v
    from components.servovalve import default_parameters
    k = default_parameters().current_gain * 2.0
    assert got[str(paper)][0] == pytest.approx(k * (1 - math.exp(-0.3 / 0.24)), rel=1e-9)
    assert got[str(second_build)][0] == pytest.approx(k * (1 - math.exp(-0.3 / 0.05)), rel=1e-9)
    assert all(len(set(v)) == 1 for v in got.values())


@pytest.mark.parametrize("editions", [(3, 3), (2, 3)], ids=["fmi3_builds", "fmi2_and_fmi3_builds"])
@pytest.mark.parametrize("order", ["paper_first", "other_first"])
def test_fmi3_builds_beside_other_builds_each_run_their_own_data(fmu_dir, second_build, editions, order):
    """The same for FMI 3.0: two FMI 3.0 builds, and an FMI 2.0 build beside an FMI 3.0 build of the other
    data, in one process (pythonfmu and pythonfmu3 loaded together)."""
    import math
    edition_dir = lambda folder, fmi: folder / "fmi3" if fmi == 3 else folder
    paper = edition_dir(fmu_dir, editions[0]) / "Servovalve.fmu"
    other = edition_dir(second_build.parent, editions[1]) / "Servovalve.fmu"
    a, b = (paper, other) if order == "paper_first" else (other, paper)
    lines = run_python(TWO_BUILDS, str(a), str(b), "0").split()
    got = {}
    for path, value in zip(lines[::2], lines[1::2]):
        got.setdefault(path, []).append(float(value))
    from components.servovalve import default_parameters
    k = default_parameters().current_gain * 2.0
    assert got[str(paper)][0] == pytest.approx(k * (1 - math.exp(-0.3 / 0.24)), rel=1e-9)
    assert got[str(other)][0] == pytest.approx(k * (1 - math.exp(-0.3 / 0.05)), rel=1e-9)
    assert all(len(set(v)) == 1 for v in got.values())


CYCLES = """
import resource, sys, json
import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
d, names, n = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
growth = {}
for name in names:
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    unzip = fmpy.extract(path)
    for i in range(n):
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        s.instantiate(); s.setupExperiment(startTime=0); s.enterInitializationMode(); s.exitInitializationMode()
        s.terminate(); s.freeInstance()
        if i == 99:
            r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    growth[name] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0   # kB on Linux
print(json.dumps(growth))
"""


def test_instantiate_free_cycles_do_not_grow_memory(fmu_dir):
    """Fast tier: 2,000 cycles of three FMUs (the slow tier runs 10,000 of each of the nine)."""
    growth = json.loads(run_python(CYCLES, str(fmu_dir), "Servovalve,Cylinder,StateFeedbackController", "2000"))
    assert all(kb < 1024 for kb in growth.values()), growth


@pytest.mark.slow
def test_ten_thousand_cycles_of_every_fmu(fmu_dir):
    growth = json.loads(run_python(CYCLES, str(fmu_dir), ",".join(FMU_NAMES), "10000", timeout=1800))
    print("peak RSS growth over 10,000 cycles [kB]:", growth)
    assert all(kb < 5 * 1024 for kb in growth.values()), growth


RESET = """
import json, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
d, inputs, source = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
def trajectory(s, vr, start, outs):
    fmi3 = isinstance(s, FMU3Slave)
    get, set_ = (s.getFloat64, s.setFloat64) if fmi3 else (s.getReal, s.setReal)
    if fmi3:
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0); s.enterInitializationMode()
    for k, v in start.items():
        set_([vr[k]], [v])
    s.exitInitializationMode()
    rows = [get(outs)]
    for n in range(25):
        s.doStep(n * 1e-3, 1e-3)
        rows.append(get(outs))
    for k, v in start.items():          # then drive it elsewhere: a reset must forget all of this
        if k in inputs_of:              # (fixed parameters may not be set after initialisation)
            set_([vr[k]], [1.5 * v])
    for n in range(25, 40):
        s.doStep(n * 1e-3, 1e-3)
    s.terminate()
    return rows
report = {}
for name, start in inputs.items():
    start = dict(start) if name != "SignalSource" else dict(source)
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    unzip = fmpy.extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs_of = {v.name for v in md.modelVariables if v.causality == "input"}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    def slave(inst):
        cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
        s = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=inst)
        s.instantiate()
        return s
    a = slave("used")
    first = trajectory(a, vr, start, outs)
    a.reset()                           # controller memory and internal integrators included
    again = trajectory(a, vr, start, outs)
    fresh = trajectory(slave("fresh"), vr, start, outs)
    report[name] = dict(reset_equals_fresh=again == fresh, first_equals_fresh=first == fresh,
                        moved=first[-1] != [0.0] * len(outs))
print(json.dumps(report))
"""


@EDITIONS
def test_reset_gives_a_fresh_instance_on_every_fmu(fmu_dir, fmi):
    assert_every_fmu(RESET, edition(fmu_dir, fmi), reset_equals_fresh=True, first_equals_fresh=True, moved=True)


POOL_EVICTION = """
import os, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
path, fmi = sys.argv[1], sys.argv[2]
md = read_model_description(path)
unzip = fmpy.extract(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
def run(name):
    cls = FMU3Slave if fmi == "3" else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    if fmi == "3":
        s.enterInitializationMode(startTime=0.0); s.setFloat64([vr["u"]], [2.0]); s.exitInitializationMode()
        s.doStep(0.0, 1e-3); x = s.getFloat64([vr["x_v"]])[0]
    else:
        s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.setReal([vr["u"]], [2.0])
        s.exitInitializationMode(); s.doStep(0.0, 1e-3); x = s.getReal([vr["x_v"]])[0]
    s.terminate(); s.freeInstance()
    return x
xs = [run(n) for n in "abcdefg"] + [run(n) for n in "gfedcba"]     # 7 names through a pool of 2
assert len(set(xs)) == 1, xs
print("ok", xs[0])
sys.exit(3)
"""


@pytest.mark.parametrize("fmi", [2, 3])
def test_a_full_instance_pool_evicts_its_oldest(fmu_dir, fmi):
    """Seven instance names through a pool of two (HYDROSERVO_INSTANCE_POOL=2): the oldest kept instance is
    freed to make room, reused ones give a fresh instance's result, the process exits with its own code."""
    import os
    path = (fmu_dir / "fmi3" if fmi == 3 else fmu_dir) / "Servovalve.fmu"
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(POOL_EVICTION), str(path), str(fmi)],
                         capture_output=True, text=True, timeout=120, env=dict(os.environ, HYDROSERVO_INSTANCE_POOL="2"))
    assert out.returncode == 3 and out.stdout.startswith("ok"), out.stderr[-3000:]
