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
import time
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


@pytest.mark.parametrize("args, made", [
    (["run", "velocity_step"], "velocity_step.csv"),
    (["sweep", "velocity_step", "--grid", "servovalve.flow_gain=0.9e-7:1.1e-7:4", "--workers", "2"], "index.csv"),
], ids=["run", "sweep_on_two_local_workers"])
def test_a_cli_run_leaves_no_unpacked_fmu(fmu_dir, tmp_path, args, made):
    """A scenario run, and a sweep whose Dask workers are multiprocessing children (no atexit)."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    r = _cli(tmp, *args, "--set", "stop_time=0.01", "--fmus", str(fmu_dir), "--out", str(tmp_path / "out"),
             "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "out" / made).exists()
    assert (tmp / f"hydroservo-fmus-{os.getuid()}").is_dir(), "the run did not unpack into its TMPDIR"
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


def test_remove_stale_removes_only_folders_no_process_holds(tmp_path):
    import fcntl

    host = socket.gethostname().replace("-", "_") or "host"
    folders = {
        "released": tmp_path / f"{host}-12345-abc",          # its lock file, held by no one (a killed process)
        "held": tmp_path / f"other_host-{os.getpid()}-abc",  # a live process, wherever it runs
        "young, no lock yet": tmp_path / f"{host}-12346-abc",
        "old, no lock": tmp_path / f"{host}-12347-abc",
        "not ours": tmp_path / "notes",
    }
    for folder in folders.values():
        (folder / "x").mkdir(parents=True)
    for key in ("released", "held"):
        (folders[key] / extraction.LOCK_FILE).write_text("")
    old = time.time() - 2 * extraction.YOUNG_S
    os.utime(folders["old, no lock"], (old, old))
    fd = os.open(folders["held"] / extraction.LOCK_FILE, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        removed = extraction.remove_stale(tmp_path)
    finally:
        os.close(fd)
    assert sorted(removed) == sorted([folders["released"], folders["old, no lock"]])
    assert [k for k, f in folders.items() if f.exists()] == ["held", "young, no lock yet", "not ours"]


@pytest.mark.parametrize("missing", [True, False])
def test_remove_stale_on_a_missing_or_empty_root(tmp_path, missing):
    parent = tmp_path / "root"
    if not missing:
        parent.mkdir()
    assert extraction.remove_stale(parent) == []


def test_a_shared_root_is_used_only_when_it_is_this_users_and_closed(tmp_path):
    """A symlinked (or another user's) hydroservo-fmus-<uid> on a shared /tmp is not used: a folder there
    could be swapped for one whose libraries a host then loads; one of ours with a looser mode is closed."""
    mine = tmp_path / "mine"
    assert extraction._private_root(mine) and (os.stat(mine).st_mode & 0o777) == 0o700
    opened = tmp_path / "opened"                # ours but opened by a umask: closed again
    opened.mkdir()
    os.chmod(opened, 0o755)
    assert extraction._private_root(opened) and (os.stat(opened).st_mode & 0o777) == 0o700
    link = tmp_path / "link"
    link.symlink_to(mine)
    assert not extraction._private_root(link)


def test_the_bench_removes_what_ecos_leaves_in_the_temporary_directory(tmp_path, monkeypatch):
    """Ecos (ecospy) unpacks every .ssp into <tmp>/ecos_ssp_<uuid> and keeps it; the bench's Ecos run removes
    the folders it added and nothing else (a stand-in for ecospy that behaves so)."""
    import sys
    import tempfile
    import types

    from scenarios.tools import bench

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    (tmp_path / "ecos_ssp_someone_elses").mkdir()

    class FakeEcos:
        def __init__(self, step_size, ssp_path):
            (tmp_path / f"ecos_ssp_{len(list(tmp_path.iterdir()))}" / "resources").mkdir(parents=True)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def init(self):
            pass

        def step_until(self, t):
            pass

        def terminate(self):
            pass

    monkeypatch.setitem(sys.modules, "ecospy", types.SimpleNamespace(EcosSimulation=FakeEcos))
    assert bench._ecos_time(tmp_path / "x.ssp", 1e-4, 0.01) >= 0.0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ecos_ssp_someone_elses"]


def test_a_forked_child_outlives_its_parent_main_and_cleans_up(fmu_dir, tmp_path):
    """A multiprocessing child (fork) that runs a scenario after its parent's main has returned: the parent's
    exit removes its folder only after joining the child, the child unpacks into a folder of its own, and
    nothing is left once both are gone."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    code = f"""
import multiprocessing as mp, time
from scenarios.run import run
def child():
    time.sleep(0.5)
    assert not run('velocity_step', fmu_dir={str(fmu_dir)!r}, stop_time=0.01).error
    assert not run('force_step', fmu_dir={str(fmu_dir)!r}, stop_time=0.001).error
if __name__ == '__main__':
    assert not run('velocity_step', fmu_dir={str(fmu_dir)!r}, stop_time=0.01).error
    mp.get_context('fork').Process(target=child).start()
"""
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(tmp), capture_output=True, text=True,
                       timeout=180)
    assert r.returncode == 0, r.stderr
    assert "Error" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert _unpacked(tmp) == []
