"""The command line as a user types it: exit codes, one-line errors, files written."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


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
