"""The C guard layer in front of pythonfmu/pythonfmu3 (components/native/): what a host may do to an FMU
without crashing it, leaking, or getting a wrong answer.  Each case runs in a fresh process
(tests/fmu/hosts/guard_probe.py, reload_memory.py), so a crash is a failing test, not a dead test run.
The systematic every-call-in-every-state suite is tests/fmu/conformance/."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

HOSTS = Path(__file__).parent / "hosts"


def probe(script: str, *args: str, timeout: float = 300) -> dict:
    out = subprocess.run([sys.executable, str(HOSTS / script), *args], capture_output=True, text=True,
                         timeout=timeout)
    assert out.returncode == 0, f"host exited {out.returncode}: {out.stderr[-2000:]}"
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("name", ["50%load", "%s%s%s%s%s%s%s%s", "%n%n", "ventil-Ä-€",
                                  pytest.param("x%" * 5_000, id="10000-chars")])
def test_instance_names_are_never_a_format(fmu_dir, name):
    """The FMI 2.0 logger takes a printf format: the guard hands the FMU's message over as text with '%'
    doubled, so a host that expands it gets the message with the instance name exactly as given (before:
    '50%load' came out as '503ad...', '%s%s...' and '%n%n' crashed the host)."""
    r = probe("guard_probe.py", "format", str(fmu_dir / "Cylinder.fmu"), name)
    assert r["step"] == 3   # a NaN input: fmi2Error
    assert r["messages"][0] == f"{name}: input Q_A = nan m3/s at t = 0 s is not finite"


def test_unsupported_and_illegal_calls_are_refused_and_change_nothing(edition):
    """Model Exchange calls, derivatives, event mode, other types, bad value references, wrong lengths, the
    independent variable, a fixed parameter in step mode, calls outside their state: each answers Error
    without reaching pythonfmu(3) (fmi3GetContinuousStateDerivatives used to crash the host), and the run
    that follows equals a fresh instance's bit for bit."""
    r = probe("guard_probe.py", "unsupported", str(edition.dir / "Servovalve.fmu"))
    assert r["statuses"] and set(r["statuses"]) == {3}, r
    assert r["equal"]


def test_fmi2_state_memory_contract(fmu_dir):
    """fmi2FreeFMUstate sets the host's pointer to NULL (a second free is harmless; it used to drive a freed
    object's reference count to 2**32 - 1); fmi2GetFMUstate into an existing state updates it in place,
    without growing (it leaked 0.4 kB a call); a pointer the FMU never handed out, garbage bytes and a short
    buffer are refused; the instance goes on."""
    r = probe("guard_probe.py", "fmi2_states", str(fmu_dir / "Servovalve.fmu"))
    assert r["null_after_free"] and r["second_free"] == 0
    assert r["updated_in_place"] and r["kb_per_get_into_existing"] < 0.05
    assert r["bogus_set"] == 3 and r["bogus_free"] == 3 and r["garbage_deserialize"] == 3
    assert r["short_buffer"] == 3 and r["goes_on"]


@pytest.mark.parametrize("name", ["Servovalve", "Cylinder"])
def test_loading_from_a_new_folder_each_time_stays_small(edition, name):
    """fmpy.simulate_fmu(file) in a loop extracts the FMU anew at every call.  The first copy of a guard
    build is the process's core; later copies forward to it and unmap with the host's dlclose, and pooled
    instances of deleted folders are freed.  Before: +350 kB (FMI 2.0) / +361 kB (FMI 3.0) per load, 50
    copies of the guard and of pythonfmu's library mapped after 50 loads."""
    r = probe("reload_memory.py", str(edition.dir / f"{name}.fmu"), "50")
    assert r["kb_per_load"] <= 20.0, r
    assert r["pythonfmu_copies"] == 1 and r["guard_copies"] == 1, r


def test_a_missing_compiler_fails_the_build_unless_unguarded(tmp_path, monkeypatch, capsys):
    """Without a C compiler the build fails with one line saying what to do; --unguarded builds FMUs without
    the guard, on purpose (before: a silent fallback to FMUs that crash hosts)."""
    import zipfile

    import build_fmus

    monkeypatch.setattr(build_fmus, "find_compiler", lambda: None)
    assert build_fmus.main(["--dest", str(tmp_path / "a"), "--quiet", "--fmi", "2", "Servovalve"]) == 2
    assert "--unguarded" in capsys.readouterr().err
    assert not (tmp_path / "a" / "Servovalve.fmu").exists()
    assert build_fmus.main(["--dest", str(tmp_path / "b"), "--quiet", "--fmi", "2", "--unguarded", "Servovalve"]) == 0
    with zipfile.ZipFile(tmp_path / "b" / "Servovalve.fmu") as z:
        names = z.namelist()
    assert not any(n.endswith("pythonfmu-export.so") for n in names)   # pythonfmu's plain binary only


def test_careless_hosts_neither_hang_nor_crash(edition):
    """An instance freed twice (it linked the pool into an endless loop), a logger that calls back into the FMU
    (it recursed until the stack overflowed; now the nested call is refused and the error still reported),
    a first instantiation refused and its folder deleted before the FMU is extracted anew (the core could no
    longer find pythonfmu's library)."""
    r = probe("guard_probe.py", "host_mishaps", str(edition.dir / "Servovalve.fmu"), timeout=120)
    assert r["double_free"] == "survived"
    assert r["step_with_reentrant_logger"] == 3 and r["nested_calls"] == [3] and r["read_after"] == 0
    assert r["empty_name"] == "refused" and r["after_folder_gone"] == 0


def test_fmus_loaded_with_rtld_global_keep_their_own_guard(edition):
    r = probe("guard_probe.py", "global_", str(edition.dir / "Servovalve.fmu"), "Servovalve,Cylinder,GearMotor",
              timeout=120)
    assert r["instantiated"] == ["Servovalve", "Cylinder", "GearMotor"]


def test_calls_after_python_is_finalised_are_refused(fmu_dir, tmp_path):
    """A C host calls fmi2Terminate and the free functions from its own atexit handler, after the guard
    released Python (it crashed, exit 139): Error and no-ops now."""
    import shutil
    import zipfile

    import fmpy
    from fmpy import read_model_description

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler")
    exe = tmp_path / "exit_host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(Path(__file__).parent / "native" / "exit_host.c"),
                    f"-I{Path(fmpy.__file__).parent / 'c-code'}", "-ldl"], check=True)
    fmu = fmu_dir / "Servovalve.fmu"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "sv")
    md = read_model_description(str(fmu))
    out = subprocess.run([str(exe), str(tmp_path / "sv" / "binaries" / "linux64" / "Servovalve.so"),
                          f"file://{tmp_path / 'sv' / 'resources'}", md.guid], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "terminate -> 3" in out.stdout and "freed instance" in out.stdout


def test_the_host_start_time_reaches_the_fmu(edition):
    """pythonfmu3 drops fmi3EnterInitializationMode's startTime (an FMI 3.0 FMU started at t = 0 whatever the
    host said); the guard hands it over through the independent variable, so both editions agree."""
    import fmpy

    r = fmpy.simulate_fmu(str(edition.dir / "SignalSource.fmu"), start_time=0.5, stop_time=0.52,
                          output_interval=0.01, start_values=dict(kind=1, time=0.3, initial=0.0, final=50.0))
    assert r["time"][0] == 0.5 and list(r["y"]) == [50.0, 50.0, 50.0]
