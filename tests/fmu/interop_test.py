"""The FMUs and scenarios in FMI tools nobody on the team wrote: libcosim, FMPy's SSP runner, a C host."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from scenarios.catalogue import resolve_scenario
from scenarios.tools.interop import compare, export_ssp, run_fmpy_ssp, run_libcosim
from scenarios.run import simulate
from scenarios.ssp import validate

#: scenarios exported and run elsewhere, with a command step after t = 0 (FMPy's runner starts every
#: connection at 0, so a step exactly at t = 0 would only show its startup convention)
CASES = [
    ("velocity_open_loop", dict(stop_time=0.3, step_time=0.01)),
    ("force_step", dict(stop_time=0.06, step_time=0.01)),
    ("velocity_step", dict(stop_time=0.3, step_time=0.01, controller="feedback_linearization")),
    ("force_p_control", dict(stop_time=0.06, step_time=0.01, Kp=2.7e-3)),
    ("position_servo", dict(stop_time=0.06, step_time=0.01)),         # a circuit built from ports
]
#: scenarios compared with our run in one Jacobi group (as both hosts step them), and the bound: in
#: position_servo the PID's command step at 10 ms reaches the servovalve one plant step late in any Jacobi
#: host, which moves the 10 mm step's pressure surge by 0.1 ms (7.7 % of p_A's range in these 60 ms against
#: our Gauss-Seidel run; docs/jacobi-hosts.md)
AGAINST_JACOBI = {"position_servo": 1e-6}


def ours(name, over, fmu_dir):
    if name in AGAINST_JACOBI:
        over = dict(over, order="jacobi")
    rs = resolve_scenario(name, dict(over, output_interval=rs_step(name, over)))
    r = simulate(rs, fmu_dir)
    assert r.ok, r.error
    return rs, r


def rs_step(name, over):
    return resolve_scenario(name, over).experiment.step_size


@pytest.fixture(scope="module")
def exported(fmu_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("ssp")
    return {name: export_ssp(name, out, over, fmu_dir) for name, over in CASES}


def test_export_is_self_contained_and_valid(exported, tmp_path):
    for name, ssp in exported.items():
        with zipfile.ZipFile(ssp) as z:
            names = z.namelist()
            z.extractall(tmp_path / name)
        assert "SystemStructure.ssd" in names and any(n.startswith("resources/") and n.endswith(".fmu") for n in names)
        assert validate(tmp_path / name / "SystemStructure.ssd") == []


@pytest.mark.parametrize("name, over", CASES)
def test_libcosim_runs_the_export(fmu_dir, exported, name, over):
    pytest.importorskip("libcosimpy", reason="libcosimpy (DNV libcosim) is not installed")
    rs, r = ours(name, over, fmu_dir)
    theirs = run_libcosim(exported[name], rs.experiment.step_size, rs.experiment.stop_time, rs.experiment.headline)
    errs = compare(r.signals, theirs, rs.experiment.headline)
    assert max(errs.values()) < AGAINST_JACOBI.get(name, 0.01), errs
    assert all(np.all(np.isfinite(theirs[c])) for c in rs.experiment.headline)


@pytest.mark.parametrize("name, over", CASES)
def test_fmpy_ssp_runner_runs_the_export(fmu_dir, exported, name, over):
    rs, r = ours(name, over, fmu_dir)
    theirs = run_fmpy_ssp(exported[name], rs.experiment.step_size, rs.experiment.stop_time, rs.experiment.headline)
    errs = compare(r.signals, theirs, rs.experiment.headline)
    assert max(errs.values()) < AGAINST_JACOBI.get(name, 0.01), errs


@pytest.mark.parametrize("name, over", [CASES[1], CASES[3]])
@pytest.mark.parametrize("bindings", [True, False], ids=["bindings", "start_values"])
def test_fmi3_export_runs_in_fmpy_as_the_fmi2_one(fmu_dir, tmp_path, name, over, bindings):
    """The FMI 3.0 FMUs exported as an .ssp: FMPy's SSP runner gives what it gives for the FMI 2.0
    export, to 1e-12 (the same loop over the same physics), with the SSD's bindings or the FMUs' own
    start values; and what our runner gives to 1 %."""
    import zipfile as zf

    three = export_ssp(name, tmp_path / "fmi3", over, fmu_dir / "fmi3")
    two = export_ssp(name, tmp_path / "fmi2", over, fmu_dir)
    with zf.ZipFile(three) as z:
        fmus = [n for n in z.namelist() if n.endswith(".fmu")]
        assert fmus and all(b'fmiVersion="3.0"' in zf.ZipFile(z.open(n)).read("modelDescription.xml") for n in fmus)
    rs, r = ours(name, over, fmu_dir)
    e = rs.experiment
    a = run_fmpy_ssp(two, e.step_size, e.stop_time, e.headline, bindings=bindings)
    b = run_fmpy_ssp(three, e.step_size, e.stop_time, e.headline, bindings=bindings)
    for c in e.headline:
        np.testing.assert_allclose(b[c], a[c], rtol=1e-12, atol=0, err_msg=c)
    assert max(compare(r.signals, b, e.headline).values()) < 0.01


def test_libcosim_and_the_container_refuse_fmi3_in_one_line(fmu_dir, tmp_path):
    from scenarios.model import ScenarioError
    from scenarios.tools.container import export_container

    ssp = export_ssp("force_step", tmp_path, dict(stop_time=0.01), fmu_dir / "fmi3")
    with pytest.raises(ScenarioError, match="libcosim loads FMI 1.0 and 2.0 FMUs only"):
        run_libcosim(ssp, 1e-4, 0.01, ["cylinder.F"])
    with pytest.raises(ScenarioError, match="nests FMI 2.0 FMUs only"):
        export_container("force_step", tmp_path, dict(stop_time=0.01), fmu_dir / "fmi3")


def test_parameter_bindings_reach_libcosim(fmu_dir, tmp_path):
    """An override travels in the SSD: a softer spool gives a different response in libcosim too."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (DNV libcosim) is not installed")
    over = dict(stop_time=0.03, step_time=0.005, **{"valve.spool_damping": 3000.0})
    ssp = export_ssp("force_step", tmp_path, over, fmu_dir)
    rs, r = ours("force_step", over, fmu_dir)
    theirs = run_libcosim(ssp, 1e-4, 0.03, ["cylinder.F"])
    assert compare(r.signals, theirs, ["cylinder.F"])["cylinder.F"] < 0.01


def _libpython() -> str | None:
    libdir, name = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("LDLIBRARY")
    for cand in (Path(libdir or "") / (name or ""), Path(libdir or "") / f"libpython{sys.version_info.major}."
                 f"{sys.version_info.minor}.so.1.0"):
        if cand.is_file():
            return str(cand)
    return None


@pytest.mark.parametrize("how", ["HYDROSERVO_LIBPYTHON", "recorded at build"])
def test_c_host_loads_and_steps_an_fmu(fmu_dir, tmp_path, fmi, how):
    """A C program (the stand-in for OpenModelica/Simulink) dlopens the Servovalve FMU and steps it;
    host3.c is the same program for the FMI 3.0 edition.  The FMU finds the Python it was built with
    by itself; HYDROSERVO_LIBPYTHON overrides it."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine (cc/gcc)")
    lib = _libpython()
    if lib is None:
        pytest.skip("this Python has no shared libpython to load into a C host")
    import fmpy
    from fmpy import read_model_description

    include = Path(fmpy.__file__).parent / "c-code"
    exe = tmp_path / "host"
    src = Path(__file__).parent / "native" / ("host3.c" if fmi == 3 else "host.c")
    subprocess.run([cc, "-O1", "-o", str(exe), str(src), f"-I{include}", "-ldl"], check=True)
    fmu = (fmu_dir / "fmi3" if fmi == 3 else fmu_dir) / "Servovalve.fmu"
    unz = tmp_path / "sv"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(unz)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    env = {k: v for k, v in os.environ.items() if k not in ("HYDROSERVO_LIBPYTHON", "LD_PRELOAD")}
    if how == "HYDROSERVO_LIBPYTHON":
        env["HYDROSERVO_LIBPYTHON"] = lib
    out = subprocess.run([str(exe), str(unz), md.coSimulation.modelIdentifier, md.guid, str(vr["u"]), "2.0", "100",
                          "0.001", str(vr["x_v"]), str(vr["Q_L"])], capture_output=True, text=True, env=env,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    x_v, q = (float(v) for v in out.stdout.split())
    ref = fmpy.simulate_fmu(str(fmu), stop_time=0.1, step_size=0.001, start_values={"u": 2.0})
    # FMPy steps with sizes t_{k+1} - t_k, which differ from 0.001 in the last bits
    assert x_v == pytest.approx(ref["x_v"][-1], rel=1e-12) and q == pytest.approx(ref["Q_L"][-1], rel=1e-12)


def test_c_host_with_a_bad_libpython_override_gets_a_clear_error(fmu_dir, tmp_path):
    """An override that cannot be loaded is an error naming it, not a silent fallback or a crash."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler on this machine (cc/gcc)")
    import fmpy
    from fmpy import read_model_description

    include = Path(fmpy.__file__).parent / "c-code"
    exe = tmp_path / "host"
    subprocess.run([cc, "-O1", "-o", str(exe), str(Path(__file__).parent / "native" / "host.c"), f"-I{include}",
                    "-ldl"], check=True)
    fmu = fmu_dir / "Servovalve.fmu"
    with zipfile.ZipFile(fmu) as z:
        z.extractall(tmp_path / "sv")
    md = read_model_description(str(fmu))
    env = dict(os.environ, HYDROSERVO_LIBPYTHON=str(tmp_path / "no-such-libpython.so"))
    out = subprocess.run([str(exe), str(tmp_path / "sv"), md.coSimulation.modelIdentifier, md.guid, "7", "2.0", "1",
                          "0.001", "10", "11"], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode not in (0, -11, 139) and "no-such-libpython.so" in out.stdout + out.stderr


@pytest.mark.parametrize("name, over", [CASES[0], CASES[3], ("velocity_step", dict(stop_time=0.3)),
                                        ("cavitation_overrunning_load", {})],
                         ids=["velocity_open_loop", "force_p_control", "velocity_step_at_t0", "two_signal_sources"])
def test_container_fmu_runs_in_fmpy(fmu_dir, tmp_path, name, over):
    """One FMU holding the whole (closed-loop) scenario, run by `fmpy simulate`, validated, same result; with
    the reference step at t = 0 too: FMPy's container copies the outputs to the inputs before the FMUs leave
    initialisation, where they report their start values (velocity_step was 10.2 % off when they reported 0);
    and with two SignalSources, each nested under a file name of its own (it was refused)."""
    import fmpy
    from fmpy.validation import validate_fmu

    from scenarios.tools.container import export_container

    fmu = export_container(name, tmp_path, over, fmu_dir)
    assert validate_fmu(str(fmu)) == []
    rs, r = ours(name, over, fmu_dir)
    h = rs.experiment.step_size
    res = fmpy.simulate_fmu(str(fmu), stop_time=rs.experiment.stop_time, step_size=h, output_interval=h)
    errs = compare(r.signals, res, rs.experiment.headline)
    assert max(errs.values()) < 0.01, errs


@pytest.mark.parametrize("name, over", [CASES[2], CASES[3]])
def test_a_master_that_applies_no_bindings_still_runs_the_scenario(fmu_dir, exported, name, over):
    """FMPy's SSP runner without a parameter set: the FMU copies inside the .ssp start from the scenario's
    values (controller gains, ...), so the result is ours; every binding is in the one parameter set."""
    from scenarios.ssp import PARAMETER_SET
    rs, r = ours(name, over, fmu_dir)
    theirs = run_fmpy_ssp(exported[name], rs.experiment.step_size, rs.experiment.stop_time, rs.experiment.headline,
                          bindings=False)
    errs = compare(r.signals, theirs, rs.experiment.headline)
    assert max(errs.values()) < 0.01, errs
    with zipfile.ZipFile(exported[name]) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    names = set(__import__("re").findall(r'ParameterSet[^>]*name="([^"]+)"', ssd))
    assert names == {PARAMETER_SET}


def test_bindings_matter_so_the_no_binding_test_can_fail(fmu_dir, tmp_path):
    """The plain FMU files without the exported start values give another closed loop (the check above
    is not vacuous): the scenario's controller gains differ from the FMUs' bundled defaults."""
    rs = resolve_scenario("force_p_control", dict(CASES[3][1]))
    ctrl = rs.system.component("controller")
    from components.controllers import pid_defaults
    assert ctrl.parameters and any(ctrl.parameters[k] != pid_defaults()[k] for k in ctrl.parameters)


@pytest.mark.parametrize("name, over", [("velocity_step", dict(stop_time=0.3)),
                                        ("force_p_control", dict(stop_time=0.06, Kp=2.7e-3))])
def test_libcosim_reproduces_a_step_at_t0(fmu_dir, tmp_path, name, over):
    """The reference steps at t = 0 as the scenarios define it: libcosim passes the outputs the FMUs hold
    after initialisation (SignalSource y(0), the controller's first sample) to the connected inputs, so it
    reproduces our run; held controller outputs are left out (libcosim records them as 0 at t = 0)."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (DNV libcosim) is not installed")
    rs, r = ours(name, over, fmu_dir)
    ssp = export_ssp(name, tmp_path, over, fmu_dir)
    columns = [c for c in rs.experiment.headline if not c.startswith("controller.")]
    theirs = run_libcosim(ssp, rs.experiment.step_size, rs.experiment.stop_time, columns)
    errs = compare(r.signals, theirs, columns)
    assert max(errs.values()) < 0.01, errs


@pytest.mark.parametrize("name, inputs, output, expected", [
    ("SignalSource", {}, "y", 2.5),
    ("PIDController", {"r": 1.0, "y": 0.2}, "u", None),
])
def test_outputs_hold_their_start_values_after_initialisation(fmu_dir, name, inputs, output, expected):
    """FMI 2.0: after exitInitializationMode the outputs hold their t0 values: a step source at t = 0 gives
    its final value, a controller its first sample computed from the inputs set during initialisation."""
    import fmpy
    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave

    from components.controllers import pid_defaults
    path = str(fmu_dir / f"{name}.fmu")
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    s = FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier=name, instanceName="init")
    s.instantiate()
    s.setupExperiment(startTime=0.0)
    s.enterInitializationMode()
    if name == "SignalSource":
        s.setReal([vr["kind"], vr["initial"], vr["final"], vr["time"]], [1.0, -1.0, 2.5, 0.0])
    for k, v in inputs.items():
        s.setReal([vr[k]], [v])
    s.exitInitializationMode()
    if expected is None:   # P + I + D of the first sample: K_p e_0 + offset (no integral yet, D_0 = 0)
        p = pid_defaults()
        expected = min(max(p.kp * 0.8 + p.u_offset, p.u_min), p.u_max)
        assert expected != 0.0
    assert s.getReal([vr[output]])[0] == pytest.approx(expected, rel=1e-12)
    s.terminate()
    s.freeInstance()


def test_export_records_extra_outputs_and_sends_signal_rates(fmu_dir, tmp_path):
    """export --output adds the variable to the .ssp's connectors, and FMPy's SSP runner records it; the
    exported sine source drives the valve's rate input (dvi_dt) as our runner does."""
    ssp = export_ssp("force_sine", tmp_path, {"outputs": "valve.v_s", "stop_time": 0.05}, fmu_dir)
    with zipfile.ZipFile(ssp) as z:
        ssd = z.read("SystemStructure.ssd").decode()
    assert 'name="v_s"' in ssd
    assert 'startConnector="dy_dt"' in ssd and 'endConnector="dvi_dt"' in ssd
    got = run_fmpy_ssp(ssp, 1e-4, 0.05, ["valve.v_s", "cylinder.F"])
    ours = simulate(resolve_scenario("force_sine", {"outputs": "valve.v_s", "stop_time": 0.05}), fmu_dir)
    assert np.all(np.isfinite(got["valve.v_s"])) and np.ptp(got["valve.v_s"]) > 0
    f = np.interp(ours.time, got["time"], got["cylinder.F"])
    assert np.max(np.abs(f - ours["cylinder.F"])) < 0.02 * np.ptp(ours["cylinder.F"])


def _flattened(ssp: Path, out: Path) -> Path:
    """``ssp`` as an importer sees it that extracts every FMU by its file name into one folder: each FMU
    moved to ``resources/<file name>`` (a later one with the same name replaces an earlier one), the SSD's
    sources pointing there."""
    import re

    with zipfile.ZipFile(ssp) as zin, zipfile.ZipFile(out, "w") as zout:
        files = {}
        for n in zin.namelist():
            if n.endswith(".fmu"):
                files[f"resources/{Path(n).name}"] = zin.read(n)
        ssd = re.sub(r'source="resources/([^"]*/)?([^"/]+\.fmu)"', r'source="resources/\2"',
                     zin.read("SystemStructure.ssd").decode())
        zout.writestr("SystemStructure.ssd", ssd)
        for n, data in files.items():
            zout.writestr(n, data)
    return out


def test_every_fmu_file_in_an_export_has_a_name_and_guid_of_its_own(fmu_dir, tmp_path):
    """The cavitation export holds two SignalSources: their files have names of their own (an importer
    that extracts by file name into one folder keeps both) and GUIDs of their own (libcosim keeps one
    extraction per GUID); the SSD names them, and reading it back gives each component its FMU."""
    import re

    from scenarios.tools.interop import _read_ssd_from_ssp

    ssp = export_ssp("cavitation_overrunning_load", tmp_path, {}, fmu_dir)
    with zipfile.ZipFile(ssp) as z:
        fmus = [n for n in z.namelist() if n.endswith(".fmu")]
        guids = [re.search(r'\sguid="([^"]+)"', zipfile.ZipFile(z.open(n)).read("modelDescription.xml").decode())
                 .group(1) for n in fmus]
    names = [Path(n).name for n in fmus]
    assert len(set(names)) == len(names) == 5 and len(set(guids)) == 5, (names, guids)
    structure = _read_ssd_from_ssp(ssp)
    assert sorted(c.source for c in structure.components) == sorted(fmus)
    assert sorted(c.fmu for c in structure.components) == sorted(
        ["ProportionalValve", "Cylinder", "TranslationalLoad", "SignalSource", "SignalSource"])


def test_an_importer_that_extracts_by_file_name_runs_the_export(fmu_dir, tmp_path):
    """FMPy's SSP runner, applying no bindings (the FMU copies' own start values), on the export flattened
    as such an importer extracts it: our result (it drove the valve with a -20 kV ramp, the load's force
    source in place of the command's)."""
    name, over = "cavitation_overrunning_load", dict(stop_time=0.06)   # the pull builds up from 0.05 to 0.052 s
    rs, r = ours(name, over, fmu_dir)
    e = rs.experiment
    flat = _flattened(export_ssp(name, tmp_path, over, fmu_dir), tmp_path / "flat.ssp")
    theirs = run_fmpy_ssp(flat, e.step_size, e.stop_time, e.headline, bindings=False)
    errs = compare(r.signals, theirs, e.headline)
    assert max(errs.values()) < 0.01, errs


def test_libcosim_runs_the_cavitation_export_within_its_jacobi_bound(fmu_dir, tmp_path):
    """libcosim (one Jacobi group) on the scenario every Jacobi host had 2.7 % off: within the bound of our
    own Jacobi order (tests/engine/accuracy_test.py) of our run, and equal to our Jacobi order to 1e-6 of range."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (DNV libcosim) is not installed")
    from ..engine.accuracy_test import JACOBI_BOUNDS

    name, over = "cavitation_overrunning_load", dict(stop_time=0.06)   # the pull builds up from 0.05 to 0.052 s
    rs, r = ours(name, over, fmu_dir)
    _, jacobi = ours(name, dict(over, order="jacobi"), fmu_dir)
    e = rs.experiment
    theirs = run_libcosim(export_ssp(name, tmp_path, over, fmu_dir), e.step_size, e.stop_time, e.headline)
    assert theirs["time"][-1] == pytest.approx(e.stop_time)        # the last step is recorded
    assert max(compare(r.signals, theirs, e.headline).values()) <= JACOBI_BOUNDS[name]
    assert max(compare(jacobi.signals, theirs, e.headline).values()) < 1e-6


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(__import__("scenarios.catalogue", fromlist=["x"]).scenario_names()))
def test_every_scenario_in_libcosim_within_its_jacobi_bound(fmu_dir, tmp_path, name):
    """Every scenario exported and run in libcosim: its headline signals (held controller outputs left out,
    libcosim records them as 0 at t = 0) within the scenario's Jacobi bound of our run."""
    pytest.importorskip("libcosimpy", reason="libcosimpy (DNV libcosim) is not installed")
    from ..engine.accuracy_test import JACOBI_BOUNDS

    rs, r = ours(name, {}, fmu_dir)
    e = rs.experiment
    columns = [c for c in e.headline if not c.startswith("controller.")]
    theirs = run_libcosim(export_ssp(name, tmp_path, {}, fmu_dir), e.step_size, e.stop_time, columns)
    errs = compare(r.signals, theirs, columns)
    assert max(errs.values()) <= JACOBI_BOUNDS[name], errs
