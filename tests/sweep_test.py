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
