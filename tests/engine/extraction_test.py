"""The master's FMU extraction folders are gone when the process that made them ends (scenarios.extraction).

Each case runs the CLI in a child process with its own TMPDIR and then looks for any unpacked FMU
(a modelDescription.xml) left under it: a scenario run, a sweep on local Dask workers (multiprocessing
children, which run no atexit handlers), and a process killed outright, whose folder the next process
removes.
"""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from scenarios import extraction

ROOT = Path(__file__).resolve().parents[2]


def _env(tmp: Path) -> dict:
    env = dict(os.environ, TMPDIR=str(tmp), PYTHONPATH=str(ROOT), MPLBACKEND="Agg")
    return env


def _unpacked(tmp: Path) -> list[Path]:
    return sorted(p.parent for p in tmp.rglob("modelDescription.xml"))


def _cli(tmp: Path, *args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "scenarios", *args], cwd=ROOT, env=_env(tmp),
                          capture_output=True, text=True, timeout=timeout)


def test_a_scenario_run_leaves_no_unpacked_fmu(fmu_dir, tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    r = _cli(tmp, "run", "velocity_step", "--set", "stop_time=0.01", "--fmus", str(fmu_dir),
             "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / "velocity_step.csv").exists()
    assert _unpacked(tmp) == []


def test_a_sweep_on_local_workers_leaves_no_unpacked_fmu(fmu_dir, tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    r = _cli(tmp, "sweep", "velocity_step", "--grid", "servovalve.flow_gain=0.9e-7:1.1e-7:4",
             "--set", "stop_time=0.01", "--workers", "2", "--fmus", str(fmu_dir),
             "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert _unpacked(tmp) == []


def test_a_killed_process_folder_is_removed_by_the_next_process(fmu_dir, tmp_path):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = ("import os, signal\nfrom scenarios.run import run\n"
            f"assert not run('velocity_step', fmu_dir={str(fmu_dir)!r}, stop_time=0.01).error\n"
            "os.kill(os.getpid(), signal.SIGKILL)\n")
    killed = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(tmp), capture_output=True,
                            text=True, timeout=120)
    assert killed.returncode == -signal.SIGKILL, killed.stderr
    assert len(_unpacked(tmp)) == 4, "the killed run should have left its four FMUs (the case under test)"
    r = _cli(tmp, "run", "velocity_step", "--set", "stop_time=0.01", "--fmus", str(fmu_dir),
             "--out", str(tmp_path / "out"), "--quiet")
    assert r.returncode == 0, r.stderr
    assert _unpacked(tmp) == []


def test_remove_stale_keeps_live_and_foreign_folders(tmp_path):
    host = socket.gethostname().replace("-", "_") or "host"
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True,
                          text=True, check=True)
    dead = int(done.stdout)
    folders = {
        "dead": tmp_path / f"{host}-{dead}-abc",
        "live": tmp_path / f"{host}-{os.getppid()}-abc",
        "other host": tmp_path / f"elsewhere-{dead}-abc",
        "not ours": tmp_path / "notes",
    }
    for folder in folders.values():
        (folder / "x").mkdir(parents=True)
    removed = extraction.remove_stale(tmp_path)
    assert removed == [folders["dead"]]
    assert [k for k, f in folders.items() if f.exists()] == ["live", "other host", "not ours"]


@pytest.mark.parametrize("missing", [True, False])
def test_remove_stale_on_a_missing_or_empty_root(tmp_path, missing):
    parent = tmp_path / "root"
    if not missing:
        parent.mkdir()
    assert extraction.remove_stale(parent) == []
