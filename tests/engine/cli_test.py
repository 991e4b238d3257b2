"""The command line as a user types it: exit codes, one-line errors, files written."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, "-m", "scenarios", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_list_shows_every_scenario_with_settings():
    out = cli("list")
    assert out.returncode == 0
    for name in ("force_step", "position_step", "force_sine", "position_sine", "force_p_control",
                 "position_pid", "velocity_step", "velocity_open_loop"):
        assert f"{name}:" in out.stdout
    assert "Kp = 0.0017 [V/N]" in out.stdout
    assert "controller = feedback_linearization" in out.stdout


def test_every_setting_has_its_own_description():
    """No parameter repeats its scenario's title where its own description belongs (list printed that for
    position_step and position_sine), and no two settings of a scenario share one."""
    from scenarios.catalogue import load_scenario, scenario_names, settable

    for name in scenario_names():
        sc = load_scenario(name)
        descriptions = [d for _, _, _, d in settable(sc)]
        assert sc.description not in descriptions, name
        assert len(set(descriptions)) == len(descriptions), name


@pytest.mark.parametrize("args", [["--help"], ["list", "--help"], ["run", "--help"], ["bench", "--help"]])
def test_help_everywhere(args):
    out = cli(*args)
    assert out.returncode == 0 and "usage" in out.stdout


def test_run_smoke(fmu_dir, tmp_path):
    """Scenario smoke test: a closed loop of each paper through the command line."""
    for name, sets in (("force_p_control", ["Kp=2.7e-3", "stop_time=0.05"]),
                       ("velocity_step", ["controller=taylor", "reference=30", "stop_time=0.2"])):
        args = ["run", name, "--out", str(tmp_path), "--fmus", str(fmu_dir), "--quiet"]
        for s in sets:
            args += ["--set", s]
        out = cli(*args)
        assert out.returncode == 0, out.stderr
        header = (tmp_path / f"{name}.csv").read_text().splitlines()[0].split(",")
        assert header[0] == "time" and "controller.u" in header
        assert (tmp_path / f"{name}.png").stat().st_size > 1000


@pytest.mark.parametrize("args, text", [
    (["run", "nope"], "unknown scenario 'nope'; valid:"),
    (["run", "force_step", "--set", "Kp=1"], "unknown setting 'Kp'; valid:"),
    (["run", "force_step", "--set", "amplitude"], "expected key=value"),
    (["run", "force_step", "--set", "amplitude=five"], "not a number"),
    (["run", "velocity_step", "--set", "controller=pid"], "valid: feedback_linearization, taylor, taylor_integral"),
    (["run", "force_step", "--set", "cylinder.mass=1", "--fmus", "FMU_DIR"], "has no parameter 'mass'; valid:"),
    (["run", "force_step", "--fmus", "/nonexistent"], "missing FMU"),
    (["bench", "--pairs", "3"], "--pairs 3 applies to --against only"),
    (["bench", "--sweep", "20", "--repeat", "5"], "--repeat 5: not used with --sweep"),
    (["bench", "--rhs", "force_step"], "force_step: not used with --rhs"),
])
def test_user_errors_are_one_line_without_traceback(fmu_dir, args, text):
    out = cli(*[str(fmu_dir) if a == "FMU_DIR" else a for a in args])
    assert out.returncode == 2
    assert text in out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_fmu_error_mid_run_exit_1_and_partial_csv(fmu_dir, tmp_path):
    out = cli("run", "force_step", "--set", "cylinder.bulk_modulus=0", "--out", str(tmp_path), "--fmus",
              str(fmu_dir), "--quiet")
    assert out.returncode == 1
    assert "cylinder" in out.stderr and "bulk_modulus = 0 Pa" in out.stderr and "Traceback" not in out.stderr
    assert (tmp_path / "force_step.csv").exists()


def test_output_records_any_variable(fmu_dir, tmp_path):
    """--output adds chamber pressures, spool velocity or an input; 'all' records every output and every
    driven input; an unknown variable is a one-line error naming the valid ones."""
    out = cli("run", "force_step", "--set", "stop_time=0.005", "--output", "cylinder.p_A", "--output",
              "valve.v_s", "--output", "valve.p_A", "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet")
    assert out.returncode == 0, out.stderr
    header = (tmp_path / "force_step.csv").read_text().splitlines()[0].split(",")
    assert {"cylinder.p_A", "valve.v_s", "valve.p_A"} <= set(header)
    import numpy as np
    data = np.genfromtxt(tmp_path / "force_step.csv", delimiter=",", names=True)
    assert np.array_equal(data["valvep_A"], data["cylinderp_A"])     # the input is its driver's value
    out = cli("run", "velocity_step", "--set", "stop_time=0.005", "--output", "all", "--fmus", str(fmu_dir),
              "--out", str(tmp_path), "--quiet")
    assert out.returncode == 0, out.stderr
    header = set((tmp_path / "velocity_step.csv").read_text().splitlines()[0].split(","))
    assert {"servovalve.t_Q", "motor.t_Q", "controller.z1_hat", "load.omega", "motor.theta"} <= header
    out = cli("run", "force_step", "--output", "cylinder.nope", "--fmus", str(fmu_dir), "--out", str(tmp_path))
    assert out.returncode == 2 and "cylinder.nope" not in out.stdout and "valid: F" in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1


def test_output_in_python_and_sweep(fmu_dir, tmp_path):
    from scenarios import run
    from scenarios.tools.sweep import run_sweep

    r = run("force_step", fmu_dir=fmu_dir, outputs=["valve.dpA_dt"], stop_time=0.005)
    assert r.ok and "valve.dpA_dt" in r.signals.dtype.names
    res = run_sweep("force_step", [dict(stop_time=0.003, outputs="cylinder.v_lin")], tmp_path, workers=1,
                    fmu_dir=fmu_dir, progress=False)
    rec = res.records[0]
    assert rec["status"] == "ok"
    assert "cylinder.v_lin" in (tmp_path / "runs" / f"{rec['id']}.csv").read_text().splitlines()[0]


def test_progress_in_a_log_is_plain_lines_and_tqdm_in_a_terminal():
    import io

    from scenarios.run import Progress

    log = io.StringIO()
    bar = Progress("study", stream=log, delay=0.0, total=50)
    for _ in range(50):
        bar.advance()
    text = log.getvalue()
    assert "\r" not in text and text.count("\n") == 10 and "100 % (50/50)" in text

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    tty = Terminal()
    bar = Progress("run", stream=tty, delay=0.0)
    for i in range(1, 101):
        bar(i / 100)
    assert "\r" in tty.getvalue() and "100%" in tty.getvalue()      # tqdm's bar, redrawn in place


@pytest.mark.parametrize("args, text", [
    (["--sample", "reference=uniform(60,5)", "--runs", "5"], "uniform(a,b) needs a <= b"),
    (["--sample", "reference=normal(50,-1)", "--runs", "5"], "needs sigma >= 0"),
    (["--sample", "reference=normal(50,inf)", "--runs", "5"], "finite numbers"),
    (["--sample", "reference=uniform(nan,1)", "--runs", "5"], "finite numbers"),
    (["--sample", "controller=choice()", "--runs", "5"], "choice needs at least one option"),
    (["--sample", "reference=rel(-2)", "--runs", "5"], "rel(f) needs 0 <= f < 1"),
    (["--sample", "reference=uniform(5,60)", "--runs", "-5"], "--runs -5: must be a whole number >= 1"),
    (["--sample", "reference=uniform(5,60)", "--runs", "1000000000"], "more than the limit of 1,000,000 points"),
    (["--sample", "reference=uniform(5,60)", "--runs", "5", "--seed", "-1"], "--seed -1"),
    (["--sample", "servovalve.nonexistent=rel(0.2)", "--runs", "5"], "servovalve has no parameter 'nonexistent'"),
    (["--grid", "reference=5:60:3", "--scheduler", "notaurl"], "expected an address like tcp://host:8786"),
    (["--grid", "reference=5:60:3", "--workers", "-1"], "--workers -1: must be a whole number from 1"),
    (["--grid", "reference=5:60:3", "--grid", "reference=1:2:2"], "reference is given twice"),
    (["--grid", "reference=5:60:1000000000"], "more than the limit of 1,000,000 points"),
    (["--grid", "reference=5:60:1000", "--grid", "load_torque=0:1:1000", "--grid", "load_on=0:1:1000"],
     "the grid (1000 x 1000 x 1000) gives 1,000,000,000 points"),
    (["--grid", "reference=5:60:30", "--max-points", "10"], "more than the limit of 10 points"),
    (["--study", "kim_robustness", "--runs", "-1"], "--runs -1: must be a whole number >= 1"),
    (["--study", "cho_kp", "--runs", "5"], "--runs applies to --study kim_robustness only"),
    (["--sample", "reference=uniform(5,60)", "--runs", "x"], "invalid int value: 'x'"),
])
def test_bad_study_definitions_are_one_line_before_anything_starts(fmu_dir, tmp_path, capsys, args, text):
    """Each refused with exit 2 and one line naming the mistake (they ended as internal errors, ran a study of
    runs that all failed, waited 31 s or allocated 7 GiB); nothing is written into --out."""
    from scenarios.tools.cli import main

    argv = ["sweep", *([] if "--study" in args else ["velocity_step"]), *args, "--fmus", str(fmu_dir), "--out",
            str(tmp_path / "out"), "--quiet"]
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and text in err, err
    assert len(err.strip().splitlines()) == 1 and "internal error" not in err
    assert not (tmp_path / "out").exists()


def test_the_installed_command_is_the_cli():
    """`pip install` puts `hydroservo` on PATH: the same commands as `python -m scenarios`, under its own name."""
    import shutil

    exe = shutil.which("hydroservo")
    if exe is None:
        pytest.skip("the package is not installed (pip install -e .)")
    out = subprocess.run([exe, "list"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "velocity_step" in out.stdout
    bad = subprocess.run([exe, "run"], capture_output=True, text=True, timeout=120)
    assert bad.returncode == 2 and "(see: hydroservo run --help)" in bad.stderr


@pytest.mark.parametrize("name, sets", [("velocity_step", ["stop_time=0.05"]),
                                        ("force_p_control", ["stop_time=0.02", "Kp=2.7e-3"])])
def test_run_one_ode_writes_the_cosimulation_columns(fmu_dir, tmp_path, name, sets):
    """``run NAME --one-ode``: the circuit as one ODE, the same CSV columns (``--output all``: every output and
    driven input) as the co-simulation, the same values to the co-simulation's accuracy."""
    import json

    import numpy as np

    tables = {}
    for mode in ("cosim", "one_ode"):
        out_dir = tmp_path / mode
        args = ["run", name, "--out", str(out_dir), "--fmus", str(fmu_dir), "--output", "all"]
        for s in sets:
            args += ["--set", s]
        out = cli(*args, *(["--one-ode"] if mode == "one_ode" else []))
        assert out.returncode == 0, out.stderr
        assert ("one ODE" in out.stdout) == (mode == "one_ode")
        lines = (out_dir / f"{name}.csv").read_text().splitlines()
        tables[mode] = (lines[0].split(","), np.array([[float(v) for v in r.split(",")] for r in lines[1:]]))
        meta = json.loads((out_dir / f"{name}.meta.json").read_text())
        assert meta["status"] == "ok" and (meta.get("model") == "one_ode") == (mode == "one_ode")
        assert (out_dir / f"{name}.png").stat().st_size > 1000
    (head_c, co), (head_o, one) = tables["cosim"], tables["one_ode"]
    assert head_o == head_c and len(head_c) > 20
    assert co.shape == one.shape
    from scenarios.catalogue import resolve_scenario

    for col in resolve_scenario(name).experiment.headline:
        j = head_c.index(col)
        rng = np.ptp(one[:, j])
        assert np.max(np.abs(co[:, j] - one[:, j])) <= 1e-2 * rng, col


def test_run_one_ode_errors_are_one_line():
    out = cli("run", "force_step", "--one-ode", "--set", "cylinder.mass=1")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "mass" in out.stderr and len(out.stderr.strip().splitlines()) == 1
