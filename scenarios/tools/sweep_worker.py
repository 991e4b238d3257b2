"""The worker's side of a study: the client's FMUs in a local cache, one run tried twice, a batch of runs.

Each worker process extracts and loads the FMUs once (the master's per-process cache) and reuses them for every
run it gets; it writes nothing but its local FMU cache, and every run's record and signals go back to the
client.
"""
from __future__ import annotations

import hashlib
import os
import pickle
import time
from pathlib import Path
from typing import Any

from .metrics import scenario_metrics
from .sweep_records import run_id


#: a run that fails is tried once more on the same worker before it is reported failed
RETRIES_PER_RUN = 1


def local_fmu_dir(blobs: dict[str, bytes]) -> Path:
    """The client's FMUs in this process's local cache, written once per content hash (worker side).

    The folder is named by a SHA-256 of names and bytes, so another study with other FMUs gets another
    folder and a worker never reads a path of the client's."""
    seen = _LOCAL_DIRS.get(id(blobs))
    if seen is not None and seen[0] is blobs and (seen[1] / "complete").exists():   # the last task's bytes
        return seen[1]
    folder = _write_local_fmus(blobs)
    _LOCAL_DIRS.clear()                              # one study at a time: keep no older bytes alive
    _LOCAL_DIRS[id(blobs)] = (blobs, folder)
    return folder


#: the last study's scattered FMU bytes and their folder: hashing 5 MB of FMUs for every batch cost about
#: 15 ms a task, more than a short run
_LOCAL_DIRS: dict[int, tuple[dict, Path]] = {}


def _write_local_fmus(blobs: dict[str, bytes]) -> Path:
    digest = hashlib.sha256()
    for n in sorted(blobs):
        digest.update(n.encode())
        digest.update(hashlib.sha256(blobs[n]).digest())
    try:
        from dask.distributed import get_worker

        base = Path(get_worker().local_directory)
    except (ImportError, ValueError):
        import tempfile

        base = Path(tempfile.gettempdir())
    folder = base / "hydroservo-fmus" / digest.hexdigest()[:16]
    if not (folder / "complete").exists():
        folder.mkdir(parents=True, exist_ok=True)
        for n, data in blobs.items():
            tmp = folder / f".{n}.fmu.{os.getpid()}"
            tmp.write_bytes(data)
            tmp.replace(folder / f"{n}.fmu")
        (folder / "complete").write_text("ok")
    return folder


def _rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc; 0 where unknown)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2 ** 20
    except (OSError, ValueError, IndexError):
        return 0.0


def run_one(name: str, settings: dict[str, Any], fmu_dir: Path, scenario: bytes | None = None) -> dict:
    """One run, tried ``1 + RETRIES_PER_RUN`` times: ``{"record": ..., "csv": text, "meta": dict}``.
    ``scenario``: the scenario ``name`` pickled, read once for a batch of runs (else it is loaded here)."""
    from ..catalogue import resolve_scenario
    from ..run import csv_text, csv_meta, simulate

    rid = run_id(name, settings)
    error = "not run"
    for attempt in range(1, RETRIES_PER_RUN + 2):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
            if scenario is not None:
                resolved = resolve_scenario(pickle.loads(scenario), settings, copy_scenario=False)
            else:
                resolved = resolve_scenario(name, settings)
            result = simulate(resolved, fmu_dir)
            if result.error:
                raise RuntimeError(result.error)
            metrics = scenario_metrics(name, resolved, result)
        except Exception as exc:             # noqa: BLE001 -- reported with the run, the study goes on
            error = (str(exc).splitlines() or [type(exc).__name__])[0][:300]
            continue
        record = dict(id=rid, scenario=name, settings=settings, metrics=metrics, status="ok",
                      wall_s=time.perf_counter() - t0, cpu_s=time.thread_time() - c0, worker_pid=os.getpid(),
                      attempts=attempt)
        return dict(record=record, csv=csv_text(result), meta=csv_meta(result))
    return dict(record=dict(id=rid, scenario=name, settings=settings, metrics={}, status="failed", error=error,
                            attempts=RETRIES_PER_RUN + 1, worker_pid=os.getpid()), csv=None, meta=None)


def run_batch(name: str, batch: list[dict[str, Any]], blobs: dict[str, bytes]) -> dict:
    """Run several points on a worker with the client's FMUs; return every run's record and signals and
    the worker's pid and RSS.  Writes nothing but the local FMU cache."""
    from ..catalogue import load_scenario

    fmu_dir = local_fmu_dir(blobs)
    try:        # read once for the batch (a file check per run was a twentieth of a short run)
        scenario = pickle.dumps(load_scenario(name), pickle.HIGHEST_PROTOCOL)
    except Exception:                        # noqa: BLE001 -- each run reports it as its own failure
        scenario = None
    results = [run_one(name, settings, fmu_dir, scenario) for settings in batch]
    return dict(results=results, worker=dict(pid=os.getpid(), rss_mb=_rss_mb()))
