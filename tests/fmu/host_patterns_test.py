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
from pathlib import Path

import pytest

from components.adapters import FMU_NAMES

from .fmu_inputs import INPUTS

HOSTS = Path(__file__).parent / "hosts"


def host_env() -> dict:
    """The environment of a host script: the repository importable, as for ``python -c`` from its root."""
    import os

    root = str(Path(__file__).resolve().parents[2])
    return dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, (root, os.environ.get("PYTHONPATH")))))

SIGNAL_SOURCE_START = {"kind": 3.0, "amplitude": 2.0, "frequency": 5.0}   # a sine: y moves


def run_python(code: "str | Path", *args: str, timeout: float = 600) -> str:
    command = [str(code)] if isinstance(code, Path) else ["-c", textwrap.dedent(code)]
    out = subprocess.run([sys.executable, *command, *args], capture_output=True, text=True, env=host_env(),
                         timeout=timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


SIMULATE_LOOP = HOSTS / "simulate_loop.py"   # a host script run in a fresh process


def assert_every_fmu(script: str, fmu_dir, **expected: bool) -> None:
    """Run ``script`` on all nine FMUs in a fresh process; each FMU's report must be ``expected``."""
    report = json.loads(run_python(script, str(fmu_dir), json.dumps(INPUTS), json.dumps(SIGNAL_SOURCE_START)))
    assert set(report) == set(FMU_NAMES)
    for name, r in report.items():
        assert r == expected, (name, r)




def edition(fmu_dir, fmi):
    return fmu_dir / "fmi3" if fmi == 3 else fmu_dir


def test_simulate_fmu_again_and_again_in_one_process(fmu_dir, fmi):
    assert_every_fmu(SIMULATE_LOOP, edition(fmu_dir, fmi), same=True, moved=True, same_in_turn=True)


TWO_BUILDS = HOSTS / "two_builds.py"   # a host script run in a fresh process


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


CYCLES = HOSTS / "cycles.py"   # a host script run in a fresh process


def test_instantiate_free_cycles_do_not_grow_memory(fmu_dir):
    """Fast tier: 2,000 cycles of three FMUs (the slow tier runs 10,000 of each of the nine)."""
    growth = json.loads(run_python(CYCLES, str(fmu_dir), "Servovalve,Cylinder,StateFeedbackController", "2000"))
    assert all(kb < 1024 for kb in growth.values()), growth


@pytest.mark.slow
def test_ten_thousand_cycles_of_every_fmu(fmu_dir):
    growth = json.loads(run_python(CYCLES, str(fmu_dir), ",".join(FMU_NAMES), "10000", timeout=1800))
    print("peak RSS growth over 10,000 cycles [kB]:", growth)
    assert all(kb < 5 * 1024 for kb in growth.values()), growth


RESET = HOSTS / "reset_every_fmu.py"   # a host script run in a fresh process


def test_reset_gives_a_fresh_instance_on_every_fmu(fmu_dir, fmi):
    assert_every_fmu(RESET, edition(fmu_dir, fmi), reset_equals_fresh=True, first_equals_fresh=True, moved=True)


POOL_EVICTION = HOSTS / "pool_eviction.py"   # a host script run in a fresh process


def test_a_full_instance_pool_evicts_its_oldest(fmu_dir, fmi):
    """Seven instance names through a pool of two (HYDROSERVO_INSTANCE_POOL=2): the oldest kept instance is
    freed to make room, reused ones give a fresh instance's result, the process exits with its own code."""
    import os
    path = (fmu_dir / "fmi3" if fmi == 3 else fmu_dir) / "Servovalve.fmu"
    out = subprocess.run([sys.executable, str(POOL_EVICTION), str(path), str(fmi)],
                         capture_output=True, text=True, timeout=120, env=dict(host_env(), HYDROSERVO_INSTANCE_POOL="2"))
    assert out.returncode == 3 and out.stdout.startswith("ok"), out.stderr[-3000:]
