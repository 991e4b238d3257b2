"""Design studies on Dask: a small sweep on 2 workers, resumption, a failing run, the index against the files."""
from __future__ import annotations

import csv
import json

import pytest

pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed")

from scenarios.tools.sweep import parse_grid, parse_samples, run_id, run_sweep  # noqa: E402


@pytest.fixture(scope="module")
def client():
    import logging

    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    c = Client(cluster)
    yield c
    c.close()
    cluster.close()


def _worker_callbacks(dask_worker):
    return {k: (pc.callback_time, pc.is_running()) for k, pc in dask_worker.periodic_callbacks.items()}


def test_preloaded_workers_leave_the_task_thread_alone(fmu_dir):
    """The preload stops the statistical profiler and slows the monitors that take the task thread's GIL."""
    from scenarios.tools.preload import STOPPED_WORKER_CALLBACKS, WORKER_CALLBACK_PERIODS_MS
    from scenarios.tools.sweep import make_client

    c, cluster = make_client(1, None)
    try:
        (callbacks,) = c.run(_worker_callbacks).values()
    finally:
        c.close()
        cluster.close()
    assert not set(STOPPED_WORKER_CALLBACKS) & set(callbacks)
    for key, period in WORKER_CALLBACK_PERIODS_MS.items():
        assert callbacks[key][0] >= period and callbacks[key][1], key


def test_the_fmu_cache_hashes_each_study_once(tmp_path):
    from scenarios.tools import sweep

    blobs = {"A": b"one", "B": b"two"}
    first = sweep.local_fmu_dir(blobs)
    assert sweep.local_fmu_dir(blobs) == first and (first / "A.fmu").read_bytes() == b"one"
    other = sweep.local_fmu_dir({"A": b"one", "B": b"three"})            # other bytes, other folder
    assert other != first and (other / "B.fmu").read_bytes() == b"three"


def index_rows(out):
    with (out / "index.csv").open() as fh:
        return list(csv.DictReader(fh))


def test_grid_and_samples_parse():
    pts = parse_grid(["Kp=1e-3:1e-2:3:log", "reference=100:200:2"])
    assert len(pts) == 6 and pts[0]["Kp"] == pytest.approx(1e-3) and pts[-1]["Kp"] == pytest.approx(1e-2)
    s = parse_samples(["a=uniform(1,2)", "b=rel(0.2)", "c=choice(x|y)"], 50, lambda k: 10.0, seed=3)
    assert len(s) == 50 and all(1 <= p["a"] <= 2 and 8 <= p["b"] <= 12 and p["c"] in "xy" for p in s)
    assert parse_samples(["a=normal(0,1)"], 5, lambda k: 0, seed=3) == parse_samples(["a=normal(0,1)"], 5,
                                                                                     lambda k: 0, seed=3)


def test_small_sweep_resume_and_failure(fmu_dir, tmp_path, client):
    points = [dict(stop_time=0.02, **{"valve.spool_mass": m}) for m in (0.05, 0.07, 0.0, 0.09)]
    res = run_sweep("force_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    assert res.failed == 1 and res.new_runs == 4
    rows = {r["id"]: r for r in index_rows(tmp_path)}
    bad = rows[run_id("force_step", points[2])]
    assert bad["status"] == "failed" and "spool_mass = 0 kg" in bad["error"]
    from scenarios.tools.sweep import summarize
    assert "first failure" in summarize(res, "grid") and "spool_mass = 0 kg" in summarize(res, "grid")
    for p in (points[0], points[1], points[3]):
        rid = run_id("force_step", p)
        assert rows[rid]["status"] == "ok"
        rec = json.loads((tmp_path / "runs" / f"{rid}.json").read_text())
        assert rec["settings"] == p and (tmp_path / rows[rid]["file"]).exists()
        assert float(rows[rid]["cylinder.F.final"]) == pytest.approx(rec["metrics"]["cylinder.F.final"])
    # a second run of the same sweep skips what is finished and retries only the failure
    again = run_sweep("force_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    assert again.skipped == 3 and again.new_runs == 1 and again.failed == 1
    assert len(index_rows(tmp_path)) == 4


def test_interrupted_sweep_resumes(fmu_dir, tmp_path, client):
    """A sweep stopped half-way (simulated by deleting finished files of a complete one) loses no other result."""
    points = [dict(stop_time=0.02, amplitude=a) for a in (1.0, 2.0, 3.0, 4.0)]
    run_sweep("force_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    before = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "runs").glob("*.json")}
    victim = run_id("force_step", points[1])
    (tmp_path / "runs" / f"{victim}.json").unlink()
    (tmp_path / "runs" / f"{victim}.csv").unlink()
    res = run_sweep("force_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=client)
    assert res.skipped == 3 and res.new_runs == 1
    after = {f.name: f.stat().st_mtime_ns for f in (tmp_path / "runs").glob("*.json")}
    assert all(after[n] == t for n, t in before.items() if not n.startswith(victim))
    assert {r["id"] for r in index_rows(tmp_path)} == {run_id("force_step", p) for p in points}


def test_unreachable_scheduler_is_one_line_within_the_timeout(fmu_dir, tmp_path):
    import subprocess
    import sys
    import time

    from scenarios.tools.sweep import SCHEDULER_TIMEOUT_S

    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "scenarios", "sweep", "force_step", "--grid", "amplitude=1:2:2",
                          "--scheduler", "tcp://127.0.0.1:9", "--fmus", str(fmu_dir), "--out", str(tmp_path),
                          "--quiet"],
                         capture_output=True, text=True, timeout=120)
    took = time.perf_counter() - t0
    assert out.returncode == 2 and out.stdout == ""
    assert out.stderr.strip().count("\n") == 0 and "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in out.stderr
    assert took < SCHEDULER_TIMEOUT_S + 15


def test_a_killed_worker_loses_nothing(fmu_dir, tmp_path):
    """SIGKILL one of two workers mid-study: its runs are retried on the other (and on its restarted
    successor), every run finishes, every record and signal file is there."""
    import logging
    import os
    import signal
    import threading

    from dask.distributed import Client, LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                           silence_logs=logging.CRITICAL)
    c = Client(cluster)
    try:
        pids = list(c.run(os.getpid).values())
        points = [dict(stop_time=0.02, reference=5.0 + 0.25 * i) for i in range(160)]
        killed = []

        def kill_when_running():
            runs = tmp_path / "runs"
            while len([f for f in runs.glob("*.json") if not f.name.endswith(".meta.json")]) < 10:
                threading.Event().wait(0.05)
            os.kill(pids[0], signal.SIGKILL)
            killed.append(pids[0])
        watcher = threading.Thread(target=kill_when_running, daemon=True)
        watcher.start()
        res = run_sweep("velocity_step", points, tmp_path, fmu_dir=fmu_dir, progress=False, client=c)
        watcher.join(timeout=5)
    finally:
        c.close()
        cluster.close()
    assert killed, "the worker was not killed during the study"
    assert res.failed == 0 and len(res.records) == len(points)
    for p in points:
        rid = run_id("velocity_step", p)
        assert (tmp_path / "runs" / f"{rid}.json").exists() and (tmp_path / "runs" / f"{rid}.csv").exists()
    assert len(index_rows(tmp_path)) == len(points)


def test_ctrl_c_leaves_a_state_the_same_command_resumes(fmu_dir, tmp_path):
    import signal
    import subprocess
    import sys
    import time

    cmd = [sys.executable, "-m", "scenarios", "sweep", "velocity_step", "--grid", "reference=5:60:240",
           "--set", "stop_time=0.02", "--workers", "1", "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    runs = tmp_path / "runs"

    def finished():
        return {f.stem for f in runs.glob("*.json") if not f.name.endswith(".meta.json")}
    deadline = time.time() + 120
    while time.time() < deadline and len(finished()) < 20:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    finished = finished()
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err and err.strip().count("\n") == 0, err
    assert 20 <= len(finished) < 240
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"{len(finished)} already done" in again.stdout
    assert len(index_rows(tmp_path)) == 240


@pytest.mark.slow
def test_ten_thousand_short_runs(fmu_dir, tmp_path):
    """10,000 velocity_step runs of 0.02 s on the local cluster (2 workers): all finish, the index has every
    run, each worker's RSS grows by less than 50 MB (the issue's bound) and here by less than 10 MB (measured:
    2 MB, 109 runs/s; a client that kept every finished future alive made it 32 MB)."""
    points = [dict(stop_time=0.02, reference=5.0 + 55.0 * i / 9999) for i in range(10_000)]
    res = run_sweep("velocity_step", points, tmp_path, workers=2, fmu_dir=fmu_dir, progress=False)
    assert res.failed == 0 and res.new_runs == 10_000
    assert len(index_rows(tmp_path)) == 10_000
    assert res.worker_rss_mb and all(b - a < 10.0 for a, b in res.worker_rss_mb.values()), res.memory_line()


@pytest.mark.parametrize("grid, sets, text", [
    ("stop_time=0.01:1e4:2", [], "1 of 2 points would fail before running; the first, point 2 (stop_time=10000)"),
    ("servovalve.nonexistent=1:2:6", [], "6 of 6 points would fail before running; the first, point 1"),
    ("reference=5:60:6", ["--set", "stop_time=1e6"], "exceeds the limit of 10,000,000 steps per run"),
    ("reference=5:60:4", ["--output", "motor.nope"], "has no output"),
])
def test_every_point_is_checked_before_a_cluster_starts(fmu_dir, tmp_path, grid, sets, text):
    """A bad point anywhere in the study (not only the first) is refused as `run` refuses it, with its reason,
    before any worker starts (these started a cluster and failed every run, saying only "6 failed")."""
    import subprocess
    import sys
    import time

    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "scenarios", "sweep", "velocity_step", "--grid", grid, *sets,
                          "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"], capture_output=True, text=True,
                         timeout=120)
    took = time.perf_counter() - t0
    assert out.returncode == 2 and text in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "runs").exists()
    print(f"refused in {took:.2f} s")


@pytest.mark.slow
def test_a_port_that_never_speaks_dask_is_one_line_within_the_timeout(fmu_dir, tmp_path):
    """A scheduler address whose port accepts the connection but never answers (it hung for more than 75 s)."""
    import socket
    import subprocess
    import sys
    import threading
    import time

    from scenarios.tools.sweep import SCHEDULER_TIMEOUT_S

    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(8)
    held = []
    threading.Thread(target=lambda: [held.append(server.accept()) for _ in range(8)], daemon=True).start()
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-m", "scenarios", "sweep", "force_step", "--grid", "amplitude=1:2:2",
                          "--scheduler", f"tcp://127.0.0.1:{server.getsockname()[1]}", "--fmus", str(fmu_dir),
                          "--out", str(tmp_path), "--quiet"], capture_output=True, text=True, timeout=120)
    took = time.perf_counter() - t0
    server.close()
    assert out.returncode == 2 and len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "cannot reach the Dask scheduler" in out.stderr and took < SCHEDULER_TIMEOUT_S + 8, (took, out.stderr)
