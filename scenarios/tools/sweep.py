"""Design studies: parameter grids and Monte Carlo samples of a scenario, run on Dask.

``python -m scenarios sweep NAME --grid key=start:stop:count[:log] ... | --sample key=dist ... --runs N
[--workers N | --scheduler ADDRESS] --out DIR``

* Execution: ``dask.distributed`` -- a local cluster of worker processes (one per core by default) or an
  existing cluster given its scheduler address.  Each worker process extracts and loads the FMUs once (the
  master's per-process cache) and reuses them for every run it gets.
* Nothing lost: every finished run is written at once (``runs/<id>.json`` with its settings and metrics, and
  ``runs/<id>.csv`` with its signals), keyed by a hash of scenario and parsed settings, each file complete or
  absent (:mod:`scenarios.files`).  ``runs/`` is the record of what is done: ``index.jsonl`` gets a line per run
  as it finishes, ``index.csv`` and ``index.parquet`` are rewritten every :data:`INDEX_EVERY_S`, and all three
  are rebuilt from ``runs/`` at the start and the end of every sweep, listing every study run into that
  folder.  Running the same sweep again skips what is finished.  A failed run (an FMU error or a worker that
  died) is retried once by Dask, then recorded with its error; the others go on.  One sweep at a time writes
  into a folder (a lock file); Ctrl-C and SIGTERM stop it after writing what finished.
* Refused before any worker starts: a study of more than :data:`MAX_POINTS` points, bad distributions, a hook
  that cannot be imported, and any point that ``run`` would refuse (unknown settings or parameters, oversize
  runs, values that are not numbers), with the first bad point's reason.  See docs/faults.md.
* Feedback: a progress bar with ETA, then a summary table and plots (metric against parameter for grids,
  histograms for samples) and the throughput in runs per second.

This module runs a study (:func:`run_sweep`: the folder, the batches, the results as they come back); the
other concerns are modules of their own, and their public names are importable from here as before:

* :mod:`.sweep_points` -- the grid and the samples (``parse_grid``, ``parse_samples``, ``default_of``);
* :mod:`.sweep_checks` -- the study checked before any worker starts (``check_points``, ``check_fmus``);
* :mod:`.sweep_records` -- the folder: run records, index files, study list, lock (``load_records``,
  ``write_index``, ``run_id``, ``FolderLock``, ``SweepResult``);
* :mod:`.sweep_cluster` -- the Dask client and cluster (``make_client``, ``check_workers``, ``check_scheduler``);
* :mod:`.sweep_worker` -- the worker's side (``run_one``, ``run_batch``, ``local_fmu_dir``);
* :mod:`.metrics` -- what a run's record holds (``scenario_metrics``; the scenario's ``metrics`` hook);
* :mod:`.sweep_summary` -- the summary table and plot (``summarize``).
"""
from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from .. import files
from ..model import ScenarioError
from .metrics import scenario_metrics
from .sweep_checks import check_fmu, check_fmus, check_points, fmu_blobs
from .sweep_cluster import (MAX_WORKERS, POLL_S, SCHEDULER_TIMEOUT_S, check_scheduler, check_workers, close_quietly,
                            completed, make_client)
from .sweep_points import MAX_POINTS, check_runs, check_seed, default_of, parse_grid, parse_samples, too_many
from .sweep_records import (INDEX_EVERY_S, LOCK_NAME, SWEEP_VERSION, FolderLock, RecordWriter, SweepResult,
                            load_done, load_records, load_studies, normalise, remove_stale_temporaries, run_id,
                            study_id, write_index, write_studies)
from .sweep_summary import plot_summary, summarize
from .sweep_worker import RETRIES_PER_RUN, local_fmu_dir, run_batch, run_one

__all__ = ["run_sweep", "run_point", "SweepInterrupted", "SweepWriteError", "RETRIES_PER_BATCH",
           # re-exported from the modules of each concern
           "scenario_metrics", "check_fmu", "check_fmus", "check_points", "fmu_blobs", "MAX_WORKERS", "POLL_S",
           "SCHEDULER_TIMEOUT_S", "check_scheduler", "check_workers", "make_client", "MAX_POINTS", "check_runs",
           "check_seed", "default_of", "parse_grid", "parse_samples", "INDEX_EVERY_S", "LOCK_NAME", "SWEEP_VERSION",
           "FolderLock", "SweepResult", "load_done", "load_records", "normalise", "run_id", "study_id",
           "write_index", "plot_summary", "summarize", "RETRIES_PER_RUN", "local_fmu_dir", "run_batch", "run_one"]


#: tasks per worker a study is cut into (:func:`_batches`), and the most runs in one task
TASKS_PER_WORKER, BATCH_MAX = 4, 50
#: a batch (several runs in one task) whose worker dies is resubmitted this many times
RETRIES_PER_BATCH = 2


class SweepInterrupted(files.Interrupted):
    """Ctrl-C or SIGTERM during a sweep: what finished is on disk, running the same sweep again resumes."""


class SweepWriteError(Exception):
    """A result file of a sweep could not be written (a full disk); what finished before is kept."""


def run_point(name: str, settings: dict[str, Any], out: str, fmu_dir: str | None) -> dict:
    """One point in this process, files written into ``out`` (no cluster): for scripts and tests."""
    from ..run import DEFAULT_FMU_DIR

    res = run_one(name, settings, Path(fmu_dir or DEFAULT_FMU_DIR))
    writer = RecordWriter(Path(out))
    try:
        writer.write(res)
    finally:
        writer.close()
    if res["record"]["status"] != "ok":
        raise RuntimeError(res["record"]["error"])
    return res["record"]


def _batches(points: list[dict], n_workers: int) -> list[list[dict]]:
    """Several runs per task (fewer round trips for short runs), still 4 tasks per worker for balance, at most
    :data:`BATCH_MAX` runs each (what a killed worker's batch can take with it).

    Shrinking batches towards the end (guided self-scheduling) was tried and was slower (62-70 against
    84-99 runs/s for 200 runs of 0.02 s): each task's result waits for a scheduler round trip through the
    busy client process before the worker gets its next task.  With runs of about 5 ms (issue 23), 200 runs of
    0.02 s on fresh 2-worker clusters, medians of 4 in turn, two sessions: 8 tasks per worker 128 and 147
    runs/s, 4 tasks 172 and 159, 2 tasks 178 and 148: 4, with a shorter tail when one worker is slower."""
    size = max(1, min(BATCH_MAX, math.ceil(len(points) / (TASKS_PER_WORKER * max(1, n_workers)))))
    return [points[i:i + size] for i in range(0, len(points), size)]


def run_sweep(name: str, points: list[dict], out: Path, workers: int | None = None, scheduler: str | None = None,
              fmu_dir: Path | None = None, progress: bool = True, client=None, label: str | None = None,
              max_points: int = MAX_POINTS) -> SweepResult:
    """Run every point not yet finished in ``out``; the client writes every file as runs come back.

    Before anything starts, the study is refused (ScenarioError) if it has more than ``max_points`` points or
    any point ``run`` would refuse, if an FMU is missing or damaged, or if another sweep writes into ``out``.
    Workers need only the installed package: the FMUs go to them once (scattered bytes, cached per content
    hash in each worker's local directory) and every run's record and signals come back to the client.
    Ctrl-C or SIGTERM: :class:`SweepInterrupted` once what finished is written; a write error (a full disk):
    :class:`SweepWriteError` naming the file."""
    from ..run import DEFAULT_FMU_DIR, Progress

    out = Path(out)
    fmu_dir = Path(fmu_dir or DEFAULT_FMU_DIR)
    if len(points) > max_points:
        raise too_many(len(points), "the study", max_points)
    if not points:
        raise ScenarioError("the study has no points")
    points = [normalise(p) for p in points]
    if workers is not None:
        check_workers(workers)
    if scheduler:
        check_scheduler(scheduler)
    blobs = fmu_blobs(name, fmu_dir)
    check_points(name, points, fmu_dir)
    ids = [run_id(name, p) for p in points]
    sid = study_id(name, ids)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    with FolderLock(out):
        remove_stale_temporaries(out)
        records = load_records(out)
        studies = load_studies(out)
        studies[sid] = dict(scenario=name, label=label or name, n_points=len(points), status="running",
                            started=time.strftime("%Y-%m-%dT%H:%M:%S%z"), points=points)
        write_studies(out, studies)
        write_index(out, list(records.values()))          # repairs a cut or stale index from runs/
        todo, seen = [], set()
        for p, rid in zip(points, ids):
            if rid not in seen and records.get(rid, {}).get("status") != "ok":
                todo.append(p)
            seen.add(rid)
        result = SweepResult(out, records=[records[r] for r in dict.fromkeys(ids) if records.get(r, {}).get("status")
                                           == "ok"], skipped=len(seen) - len(todo))
        status = "running"
        try:
            if todo:
                _run_todo(name, todo, out, workers, scheduler, progress, client, blobs, records, result, sid, Progress)
            status = "complete"
        except SweepInterrupted:
            status = "interrupted"
            raise
        except BaseException:
            status = "failed"
            raise
        finally:
            # the first error is the one reported; the index and study list are rebuilt if the disk lets us
            try:
                write_index(out, list(records.values()))
                studies[sid].update(status=status, ended=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                    done=len(result.records), failed=result.failed)
                write_studies(out, studies)
            except OSError as exc:
                if status in ("complete",):
                    raise SweepWriteError(f"cannot write {exc.filename}: {exc.strerror}; every run is kept in "
                                          f"{out / 'runs'}; free space and run the same command again to rebuild "
                                          "the index") from None
    return result


def _run_todo(name, todo, out, workers, scheduler, progress, client, blobs, records, result, sid, Progress) -> None:
    own = client is None
    cluster = None
    bar = None
    writer = RecordWriter(out, sid)
    t0 = time.perf_counter()
    with files.StopFlag() as stop:
        try:
            if stop.pressed:                     # a signal while the folder was read (an outer flag took it)
                raise KeyboardInterrupt
            if own:
                try:
                    client, cluster = make_client(workers, scheduler)
                except ScenarioError:
                    raise
                except Exception as exc:         # noqa: BLE001 -- workers killed while starting, a bad host
                    if stop.pressed:
                        raise KeyboardInterrupt from None
                    raise ScenarioError(f"cannot start the Dask cluster: {type(exc).__name__}: "
                                        f"{(str(exc).splitlines() or [''])[0][:200]}") from None
            if stop.pressed:
                raise KeyboardInterrupt
            bar = Progress(f"sweep {name}", delay=0.0, total=len(todo)) if progress else None
            _run_batches(client, name, todo, blobs, writer, result, bar, stop, records)
        except KeyboardInterrupt:
            raise SweepInterrupted(f"interrupted ({stop.name}): {result.new_runs} of {len(todo)} new runs finished "
                                   f"and kept in {out}; run the same command again to resume") from None
        except files.WriteError as exc:
            raise SweepWriteError(f"cannot write {exc.filename}: {exc.strerror}; the {result.new_runs} runs finished "
                                  f"before are kept in {out}; free space and run the same command again to "
                                  "resume") from None
        finally:
            result.wall_s = time.perf_counter() - t0
            writer.close()
            if bar:
                bar.close()
            if own and client is not None:
                close_quietly(client, cluster)


def _run_batches(client, name, todo, blobs, writer, result, bar, stop=None, records=None) -> None:
    blob_future = client.scatter([blobs], broadcast=True, hash=False)[0]
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    batches = _batches(todo, n_workers)
    futures = {client.submit(run_batch, name, b, blob_future, retries=RETRIES_PER_BATCH, pure=False): b
               for b in batches}
    try:
        _collect(name, futures, writer, result, bar, stop, records if records is not None else {})
    except BaseException:
        client.cancel(list(futures))           # a cluster of one's own would go on running the rest
        raise


def _count(written, records, result) -> None:
    for rec in written:
        records[rec["id"]] = rec
        result.records.append(rec)
        result.failed += rec["status"] != "ok"
        result.new_runs += 1


def _collect(name, futures, writer, result, bar, stop, records) -> None:
    """Write every batch's runs as it comes back (and the index at most every :data:`INDEX_EVERY_S`)."""
    last_index = time.perf_counter()
    for fut in completed(futures, stop):
        batch = futures.pop(fut)
        try:
            payload = fut.result()
        except Exception as exc:             # the batch's workers died every time
            if stop is not None and stop.pressed:
                raise KeyboardInterrupt from None    # workers killed by the same SIGTERM: not failed runs
            why = (str(exc).splitlines() or [type(exc).__name__])[0][:300]
            payload = dict(results=[dict(record=dict(id=run_id(name, p), scenario=name, settings=p, metrics={},
                                                     status="failed", error=why), csv=None, meta=None)
                                    for p in batch], worker=None)
        try:
            written = writer.write_batch(payload["results"])
        except Exception as exc:
            _count(getattr(exc, "written", ()), records, result)     # the runs before the failed file are kept
            raise
        _count(written, records, result)
        if payload["worker"]:
            result.note_worker(payload["worker"])
        if bar:
            bar.advance(len(batch))
        del fut, payload                     # the batch's results are written: let the client drop them
        if time.perf_counter() - last_index > INDEX_EVERY_S:
            write_index(writer.runs.parent, list(records.values()), jsonl=False)
            last_index = time.perf_counter()
