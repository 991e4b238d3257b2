"""A study on a cluster that shares no files with the client: a scheduler and two workers started as their own
processes on 127.0.0.1, each worker in a mount namespace where the client's folder is an empty tmpfs."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed")

from scenarios.tools.sweep import run_id, run_sweep  # noqa: E402


def _can_hide_folders() -> bool:
    if shutil.which("unshare") is None:
        return False
    probe = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs none /mnt"], capture_output=True)
    return probe.returncode == 0


@pytest.fixture
def cluster(tmp_path):
    if not _can_hide_folders():
        pytest.skip("needs unshare -m and mount (root or CAP_SYS_ADMIN) to hide the client's folder")
    client_root = tmp_path / "client"
    client_root.mkdir()
    sched_dir = tmp_path / "scheduler"
    sched_dir.mkdir()
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_dir / "s.json")],
                              cwd=sched_dir, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        deadline = time.time() + 60
        while not (sched_dir / "s.json").exists() and time.time() < deadline:
            time.sleep(0.1)
        address = json.loads((sched_dir / "s.json").read_text())["address"]
        for i in range(2):
            wdir = tmp_path / f"worker{i}"
            wdir.mkdir()
            worker = (f"mount -t tmpfs none {client_root} && exec {sys.executable} -m distributed.cli.dask_worker "
                      f"{address} --nthreads 1 --nworkers 1 --no-dashboard --local-directory {wdir}")
            procs.append(subprocess.Popen(["unshare", "-m", "sh", "-c", worker], cwd=wdir,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        yield address, client_root
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_study_without_a_shared_file_system(fmu_dir, cluster):
    from dask.distributed import Client

    address, client_root = cluster
    fmus, out = client_root / "fmus", client_root / "out"
    fmus.mkdir()
    for f in fmu_dir.glob("*.fmu"):
        shutil.copy(f, fmus / f.name)
    client = Client(address, timeout=30)
    try:
        client.wait_for_workers(2, timeout=60)
        # the workers cannot see the client's FMUs or --out
        seen = client.run(lambda p: os.path.exists(p), str(fmus / "GearMotor.fmu"))
        assert len(seen) == 2 and not any(seen.values())
        points = [dict(stop_time=0.02, reference=5.0 + i) for i in range(30)]
        res = run_sweep("velocity_step", points, out, fmu_dir=fmus, progress=False, client=client)
        assert res.failed == 0 and res.new_runs == 30, [r.get("error") for r in res.records][:3]
        assert len({r["worker_pid"] for r in res.records}) == 2             # both workers ran
        for p in points:
            rid = run_id("velocity_step", p)
            assert (out / "runs" / f"{rid}.json").exists() and (out / "runs" / f"{rid}.csv").exists()
        import pyarrow.parquet as pq
        table = pq.read_table(out / "index.parquet")
        assert table.num_rows == 30 and set(table.column("status").to_pylist()) == {"ok"}
        assert sorted(table.column("id").to_pylist()) == sorted(run_id("velocity_step", p) for p in points)
        again = run_sweep("velocity_step", points, out, fmu_dir=fmus, progress=False, client=client)
        assert again.skipped == 30 and again.new_runs == 0
    finally:
        client.close()


def test_completed_hands_over_every_future_once_and_sees_a_stop_flag():
    """scenarios.tools.sweep_cluster.completed: futures finished before, after and cancelled, each handed
    over once; a stop flag raised while it waits ends the wait within POLL_S."""
    import threading

    from dask.distributed import Client, Event

    from scenarios.tools.sweep_cluster import completed

    class Flag:
        pressed = False

    with Client(processes=False, n_workers=1, threads_per_worker=2, dashboard_address=None) as client:
        early = [client.submit(lambda i: i, i, pure=False) for i in range(3)]
        for f in early:
            f.result()
        late = [client.submit(lambda i: (time.sleep(0.05), i)[1], i, pure=False) for i in (10, 11)]
        cancelled = client.submit(lambda e: e.wait(), Event("never"), pure=False)
        cancelled.cancel()
        futures = {f: None for f in early + late + [cancelled]}
        got = list(completed(futures, Flag()))
        assert sorted(f.key for f in got) == sorted(f.key for f in futures)
        assert len(got) == len(futures)

        blocked = {client.submit(lambda e: e.wait(), Event("blocked"), pure=False): None}
        flag = Flag()
        threading.Timer(0.1, lambda: setattr(flag, "pressed", True)).start()
        with pytest.raises(KeyboardInterrupt):           # without the flag this would wait for ever
            list(completed(blocked, flag))
        Event("blocked").set()
