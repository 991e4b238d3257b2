"""Design studies: parameter grids and Monte Carlo samples of a scenario, run on Dask.

``python -m scenarios sweep NAME --grid key=start:stop:count[:log] ... | --sample key=dist ... --runs N
[--workers N | --scheduler ADDRESS] --out DIR``

* Execution: ``dask.distributed`` -- a local cluster of worker processes (one per core by default) or an
  existing cluster given its scheduler address.  Each worker process extracts and loads the FMUs once (the
  master's per-process cache) and reuses them for every run it gets.
* Nothing lost: every finished run is written at once (``runs/<id>.json`` with its settings and metrics, and
  ``runs/<id>.csv`` with its signals), keyed by a hash of scenario and settings; ``index.csv`` lists them all
  and is rewritten as runs complete.  Running the same sweep again skips what is finished.  A failed run (an
  FMU error or a worker that died) is retried once by Dask, then recorded with its error; the others go on.
* Feedback: a progress bar with ETA, then a summary table and plots (metric against parameter for grids,
  histograms for samples) and the throughput in runs per second.

Distributions for ``--sample``: ``uniform(a,b)``, ``normal(mu,sigma)``, ``rel(f)`` (uniform within +-f of the
scenario's default value of that key), ``choice(a|b|c)``.
"""
from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..model import ScenarioError

SWEEP_VERSION = 1


# --- what a run computes ---------------------------------------------------------------------------------
def scenario_metrics(name: str, resolved, result) -> dict[str, float]:
    """Metrics of one run: final and extreme values of the headline signals, plus the scenario's own."""
    m: dict[str, float] = {}
    sig = result.signals
    for col in resolved.experiment.headline:
        v = sig[col]
        m[f"{col}.final"] = float(v[-1])
        m[f"{col}.max"] = float(np.max(v))
    # growth of the oscillation of the first headline signal: > 1 means it is growing (unstable)
    h0 = sig[resolved.experiment.headline[0]]
    n10 = max(2, h0.size // 10)
    prev, last = np.ptp(h0[-2 * n10:-n10]), np.ptp(h0[-n10:])
    m["tail_growth"] = float(last / prev) if prev > 0 else (math.inf if last > 0 else 1.0)
    if "controller.r" in sig.dtype.names:
        r = float(sig["controller.r"][-1])
        y = sig["motor.omega"] if "motor.omega" in sig.dtype.names else sig["cylinder.F"]
        if r:
            m["steady_state_error"] = float((r - y[-1]) / r)
            before = sig["time"] < (resolved.values.get("load_on", math.inf) if resolved.values.get("load_torque")
                                    else math.inf)
            m["overshoot_pct"] = float(100 * max(0.0, (np.max(y[before]) - r) / abs(r)))
            tail = sig["time"] >= sig["time"][-1] - 0.05
            m["settled"] = float(np.ptp(y[tail]) < 0.01 * abs(r))
    if name == "velocity_step" and resolved.values.get("load_torque"):
        from ..papers.reproduce_kim import Run, step_metrics
        v = resolved.values
        run = Run("sweep", "", "", v["reference"], v["load_torque"], v["load_on"], v["load_off"])
        km = step_metrics(sig["time"], sig["motor.omega"], sig["itae.omega"], run, sig["ideal.omega"])
        m["load_dip"] = km["load_dip"] if km["load_dip"] is not None else math.nan
        m["recovery_s"] = km["recovery_s"] if km["recovery_s"] is not None else math.nan
        m["ss_error_0p9s"] = km["ss_error_0p9s"]
    return m


def run_id(name: str, settings: dict[str, Any]) -> str:
    text = json.dumps([name, sorted((k, float(v) if isinstance(v, (int, float)) else v) for k, v in
                                    settings.items())], sort_keys=True)
    return hashlib.sha1(text.encode()).hexdigest()[:16]


#: a run that fails is tried once more on the same worker before it is reported failed
RETRIES_PER_RUN = 1
#: a batch (several runs in one task) whose worker dies is resubmitted this many times
RETRIES_PER_BATCH = 2
#: how long to wait for a given scheduler before a one-line error [s]
SCHEDULER_TIMEOUT_S = 10.0
#: index.csv and index.parquet are rewritten at most this often while a study runs [s] (index.jsonl per run)
INDEX_EVERY_S = 10.0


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


def run_one(name: str, settings: dict[str, Any], fmu_dir: Path) -> dict:
    """One run, tried ``1 + RETRIES_PER_RUN`` times: ``{"record": ..., "csv": text, "meta": dict}``."""
    from ..catalogue import resolve_scenario
    from ..run import csv_text, csv_meta, simulate

    rid = run_id(name, settings)
    error = "not run"
    for attempt in range(1, RETRIES_PER_RUN + 2):
        t0, c0 = time.perf_counter(), time.thread_time()
        try:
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
    fmu_dir = local_fmu_dir(blobs)
    results = [run_one(name, settings, fmu_dir) for settings in batch]
    return dict(results=results, worker=dict(pid=os.getpid(), rss_mb=_rss_mb()))


def run_point(name: str, settings: dict[str, Any], out: str, fmu_dir: str | None) -> dict:
    """One point in this process, files written into ``out`` (no cluster): for scripts and tests."""
    from ..run import DEFAULT_FMU_DIR

    res = run_one(name, settings, Path(fmu_dir or DEFAULT_FMU_DIR))
    writer = _Writer(Path(out))
    writer.write(res)
    writer.close()
    if res["record"]["status"] != "ok":
        raise RuntimeError(res["record"]["error"])
    return res["record"]


# --- the points ------------------------------------------------------------------------------------------
def parse_grid(items: list[str]) -> list[dict[str, float]]:
    axes = []
    for item in items:
        key, _, spec = item.partition("=")
        parts = spec.split(":")
        if not key or len(parts) not in (3, 4):
            raise ScenarioError(f"--grid {item!r}: expected key=start:stop:count[:log]")
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ScenarioError(f"--grid {item!r}: start, stop must be numbers and count an integer") from None
        if n < 1:
            raise ScenarioError(f"--grid {item!r}: count must be >= 1")
        if len(parts) == 4:
            if parts[3] != "log" or a <= 0 or b <= 0:
                raise ScenarioError(f"--grid {item!r}: ':log' needs positive start and stop")
            values = np.geomspace(a, b, n)
        else:
            values = np.linspace(a, b, n)
        axes.append((key, [float(v) for v in values]))
    points = [{}]
    for key, values in axes:
        points = [dict(p, **{key: v}) for p in points for v in values]
    return points


_DIST = re.compile(r"^(uniform|normal|rel|choice)\((.*)\)$")


def parse_samples(items: list[str], runs: int, defaults: Callable[[str], float], seed: int = 1) -> list[dict]:
    rng = np.random.default_rng(seed)
    draws: dict[str, list] = {}
    for item in items:
        key, _, spec = item.partition("=")
        m = _DIST.match(spec.strip())
        if not key or not m:
            raise ScenarioError(f"--sample {item!r}: expected key=uniform(a,b) | normal(mu,sigma) | rel(f) | "
                                "choice(a|b|...)")
        kind, args = m.group(1), m.group(2)
        if kind == "choice":
            options = [a.strip() for a in args.split("|") if a.strip()]
            draws[key] = [options[i] for i in rng.integers(0, len(options), runs)]
            continue
        try:
            nums = [float(a) for a in args.split(",")]
        except ValueError:
            raise ScenarioError(f"--sample {item!r}: arguments must be numbers") from None
        if kind == "uniform" and len(nums) == 2:
            draws[key] = list(rng.uniform(nums[0], nums[1], runs))
        elif kind == "normal" and len(nums) == 2:
            draws[key] = list(rng.normal(nums[0], nums[1], runs))
        elif kind == "rel" and len(nums) == 1:
            base = defaults(key)
            draws[key] = list(base * (1 + rng.uniform(-nums[0], nums[0], runs)))
        else:
            raise ScenarioError(f"--sample {item!r}: wrong number of arguments for {kind}")
    return [{k: (float(v[i]) if not isinstance(v[i], str) else v[i]) for k, v in draws.items()} for i in range(runs)]


def default_of(name: str, key: str) -> float:
    """The default value of a sweep key (named parameter or instance.parameter) of a scenario."""
    from ..catalogue import load_scenario
    from ..reference import component_parameters
    from ..catalogue import resolve_scenario

    sc = load_scenario(name)
    if key in sc.parameters:
        return sc.parameters[key].default
    if "." in key:
        inst, var = key.split(".", 1)
        return float(component_parameters(resolve_scenario(name, {}), inst)[var])
    raise ScenarioError(f"rel() needs a default for {key!r}")


# --- running -------------------------------------------------------------------------------------------------
@dataclass
class SweepResult:
    out: Path
    records: list[dict] = field(default_factory=list)
    skipped: int = 0
    failed: int = 0
    wall_s: float = 0.0
    new_runs: int = 0
    #: per worker pid: RSS [MB] after its first and after its latest batch
    worker_rss_mb: dict[int, list[float]] = field(default_factory=dict)

    @property
    def runs_per_s(self) -> float:
        return self.new_runs / self.wall_s if self.wall_s > 0 else math.nan

    def note_worker(self, info: dict) -> None:
        first_last = self.worker_rss_mb.setdefault(int(info["pid"]), [info["rss_mb"], info["rss_mb"]])
        first_last[1] = info["rss_mb"]

    def memory_line(self) -> str:
        if not self.worker_rss_mb:
            return "worker RSS: not measured"
        parts = [f"pid {pid} {a:.0f} -> {b:.0f} MB ({b - a:+.1f})" for pid, (a, b) in sorted(self.worker_rss_mb.items())]
        return "worker RSS (after the first batch -> after the last): " + "; ".join(parts)


def load_done(out: Path) -> dict[str, dict]:
    done = {}
    for f in (out / "runs").glob("*.json"):
        try:
            rec = json.loads(f.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if rec.get("status") == "ok" and (out / "runs" / f"{rec['id']}.csv").exists():
            done[rec["id"]] = rec
    return done


def _index_rows(records: list[dict]) -> tuple[list[str], list[dict]]:
    keys = sorted({k for r in records for k in r.get("settings", {})})
    mkeys = sorted({k for r in records for k in r.get("metrics", {})})
    cols = ["id", "status", "error"] + keys + mkeys + ["wall_s", "file"]
    rows = []
    for r in sorted(records, key=lambda r: r["id"]):
        s, m = r.get("settings", {}), r.get("metrics", {})
        row = dict(id=r["id"], status=r["status"], error=r.get("error", ""))
        row.update({k: s.get(k) for k in keys})
        row.update({k: m.get(k) for k in mkeys})
        row.update(wall_s=r.get("wall_s"), file=f"runs/{r['id']}.csv" if r["status"] == "ok" else "")
        rows.append(row)
    return cols, rows


def write_index(out: Path, records: list[dict]) -> None:
    """``index.csv`` and ``index.parquet`` of every record, each written atomically (batched: not per run)."""
    cols, rows = _index_rows(records)
    tmp = out / "index.csv.tmp"
    with tmp.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for row in rows:
            w.writerow(["" if row[c] is None else row[c] for c in cols])
    tmp.replace(out / "index.csv")
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:                      # pragma: no cover - pyarrow is a dependency
        return
    columns = {}
    for c in cols:
        values = [row[c] for row in rows]
        if all(v is None or isinstance(v, (int, float)) for v in values):
            columns[c] = pa.array([None if v is None else float(v) for v in values], pa.float64())
        else:
            columns[c] = pa.array([None if v is None else str(v) for v in values], pa.string())
    tmp = out / "index.parquet.tmp"
    pq.write_table(pa.table(columns), tmp)
    tmp.replace(out / "index.parquet")


class _Writer:
    """The client's side: every returned run becomes ``runs/<id>.csv``, ``.meta.json`` and, last and atomically,
    ``runs/<id>.json`` (what resuming counts as done); one line per run is appended to ``index.jsonl``."""

    def __init__(self, out: Path):
        self.runs = out / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)
        self.jsonl = (out / "index.jsonl").open("a")

    def write(self, res: dict) -> dict:
        rec = res["record"]
        rid = rec["id"]
        # one-line JSON: json's C encoder (an indented file takes its Python encoder, 4 times slower, and
        # the client's time is taken from the workers on a small machine); the record's text goes to both
        # its file and the index
        text = json.dumps(rec, default=float)
        if rec["status"] == "ok":
            (self.runs / f"{rid}.csv").write_text(res["csv"])
            (self.runs / f"{rid}.meta.json").write_text(json.dumps(res["meta"], default=float))
            target = self.runs / f"{rid}.json"
        else:
            target = self.runs / f"{rid}.failed.json"
        tmp = target.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(target)                          # atomic: a half-written result never counts as done
        self.jsonl.write(text + "\n")
        return rec

    def close(self) -> None:
        self.jsonl.close()


class SweepInterrupted(Exception):
    """Ctrl-C during a sweep: what finished is on disk, running the same sweep again resumes."""


def make_client(workers: int | None, scheduler: str | None):
    """A client of the given scheduler (one-line error if it is not reachable within
    :data:`SCHEDULER_TIMEOUT_S`) or of a new local cluster of ``workers`` processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise ScenarioError(f"cannot reach the Dask scheduler at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s "
                                f"({type(exc).__name__})") from None
    n = workers or os.cpu_count() or 1
    import logging

    import warnings

    # failed runs are reported in the index and the summary; keep the workers' own tracebacks out of the console,
    # and the scheduler's "port 8787 is already in use" (a second local cluster) too
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=logging.CRITICAL, preload=["scenarios.tools.preload"])
    return Client(cluster), cluster


def fmu_blobs(name: str, fmu_dir: Path) -> dict[str, bytes]:
    """The bytes of the FMUs scenario ``name`` uses, to ship to the workers."""
    from ..catalogue import resolve_scenario

    names = sorted({c.fmu for c in resolve_scenario(name, {}).system.components})
    missing = [n for n in names if not (fmu_dir / f"{n}.fmu").exists()]
    if missing:
        raise ScenarioError(f"missing FMU {fmu_dir / (missing[0] + '.fmu')}; build it with: python build_fmus.py")
    return {n: (fmu_dir / f"{n}.fmu").read_bytes() for n in names}


def _batches(points: list[dict], n_workers: int) -> list[list[dict]]:
    """Several runs per task (fewer round trips for short runs), still 8 tasks per worker for balance.

    Shrinking batches towards the end (guided self-scheduling) was tried and was slower (62-70 against
    84-99 runs/s for 200 runs of 0.02 s): each task's result waits for a scheduler round trip through the
    busy client process before the worker gets its next task."""
    size = max(1, min(50, math.ceil(len(points) / (8 * max(1, n_workers)))))
    return [points[i:i + size] for i in range(0, len(points), size)]


def run_sweep(name: str, points: list[dict], out: Path, workers: int | None = None, scheduler: str | None = None,
              fmu_dir: Path | None = None, progress: bool = True, client=None) -> SweepResult:
    """Run every point not yet finished in ``out``; the client writes every file as runs come back.

    Workers need only the installed package: the FMUs go to them once (scattered bytes, cached per content
    hash in each worker's local directory) and every run's record and signals come back to the client."""
    from ..catalogue import resolve_scenario
    from ..run import DEFAULT_FMU_DIR, Progress

    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for p in points[:1]:
        resolve_scenario(name, p)            # fail fast on bad keys, before any worker starts
    blobs = fmu_blobs(name, Path(fmu_dir or DEFAULT_FMU_DIR))
    done = load_done(out)
    todo = [p for p in points if run_id(name, p) not in done]
    result = SweepResult(out, records=[done[run_id(name, p)] for p in points if run_id(name, p) in done],
                         skipped=len(points) - len(todo))
    (out / "sweep.json").write_text(json.dumps(dict(version=SWEEP_VERSION, scenario=name, points=points),
                                               indent=1, default=float))
    if not todo:
        write_index(out, result.records)
        return result
    own = client is None
    cluster = None
    if own:
        client, cluster = make_client(workers, scheduler)
    bar = Progress(f"sweep {name}", delay=0.0, total=len(todo)) if progress else None
    writer = _Writer(out)
    t0 = time.perf_counter()
    try:
        with _CtrlC() as ctrl_c:
            _run_batches(client, name, todo, blobs, writer, result, bar, ctrl_c)
    except KeyboardInterrupt:
        raise SweepInterrupted(f"interrupted: {result.new_runs} of {len(todo)} new runs finished and kept in {out}; "
                               "run the same command again to resume") from None
    finally:
        result.wall_s = time.perf_counter() - t0
        writer.close()
        write_index(out, result.records)
        if bar:
            bar.close()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
    return result


class _CtrlC:
    """Ctrl-C as a flag the client's loop checks, instead of a KeyboardInterrupt raised wherever the main
    thread happens to be: one that lands in a garbage-collector callback (Dask's client has one) or a
    ``__del__`` is ignored by Python, and the study then ran on to its end (seen in a test)."""

    def __init__(self):
        self.pressed = False
        self._previous = None

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._press)
        return self

    def _press(self, signum, frame):
        self.pressed = True

    def __exit__(self, *exc):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            # a handler installed outside Python reads as None: put Python's default back then
            signal.signal(signal.SIGINT, self._previous if self._previous is not None else signal.default_int_handler)
        return False


#: how often the client looks at Ctrl-C while it waits for the next batch [s]
POLL_S = 0.05


def _completed(futures, ctrl_c):
    """The futures as they finish (``as_completed`` copies the keys, and each one is dropped here once handed
    over, so no list keeps the workers' results alive); KeyboardInterrupt as soon as Ctrl-C was pressed."""
    from dask.distributed import as_completed

    pending = as_completed(futures)
    done = []
    while done or not pending.is_empty():
        if ctrl_c is not None and ctrl_c.pressed:
            raise KeyboardInterrupt
        if not done:
            done = pending.next_batch(block=False)
            if not done:
                time.sleep(POLL_S)
            continue
        yield done.pop(0)


def _run_batches(client, name, todo, blobs, writer, result, bar, ctrl_c=None) -> None:
    blob_future = client.scatter([blobs], broadcast=True, hash=False)[0]
    n_workers = max(1, len(client.scheduler_info().get("workers", {})))
    batches = _batches(todo, n_workers)
    futures = {client.submit(run_batch, name, b, blob_future, retries=RETRIES_PER_BATCH, pure=False): b
               for b in batches}
    try:
        _collect(name, futures, writer, result, bar, ctrl_c)
    except KeyboardInterrupt:
        client.cancel(list(futures))           # a cluster of one's own would go on running the rest
        raise


def _collect(name, futures, writer, result, bar, ctrl_c) -> None:
    """Write every batch's runs as it comes back (and the index at most every :data:`INDEX_EVERY_S`)."""
    last_index = time.perf_counter()
    for fut in _completed(futures, ctrl_c):
        batch = futures.pop(fut)
        try:
            payload = fut.result()
        except Exception as exc:             # the batch's workers died every time
            why = (str(exc).splitlines() or [type(exc).__name__])[0][:300]
            payload = dict(results=[dict(record=dict(id=run_id(name, p), scenario=name, settings=p, metrics={},
                                                     status="failed", error=why), csv=None, meta=None)
                                    for p in batch], worker=None)
        for res in payload["results"]:
            rec = writer.write(res)
            result.records.append(rec)
            result.new_runs += 1
            result.failed += rec["status"] != "ok"
        if payload["worker"]:
            result.note_worker(payload["worker"])
        if bar:
            bar.advance(len(batch))
        if time.perf_counter() - last_index > INDEX_EVERY_S:
            write_index(writer.runs.parent, result.records)
            last_index = time.perf_counter()


# --- summary ----------------------------------------------------------------------------------------------
def summarize(result: SweepResult, kind: str) -> str:
    ok = [r for r in result.records if r["status"] == "ok"]
    lines = [f"{len(result.records)} runs: {len(ok)} ok, {result.failed} failed, {result.skipped} already done; "
             f"{result.new_runs} new in {result.wall_s:.1f} s = {result.runs_per_s:.2f} runs/s", result.memory_line()]
    if not ok:
        return "\n".join(lines)
    mkeys = sorted({k for r in ok for k in r["metrics"]})
    lines.append(f"{'metric':<32} {'min':>12} {'mean':>12} {'max':>12}")
    for k in mkeys:
        v = np.array([r["metrics"].get(k, np.nan) for r in ok], dtype=float)
        if np.all(np.isnan(v)):
            continue
        lines.append(f"{k:<32} {np.nanmin(v):12.4g} {np.nanmean(v):12.4g} {np.nanmax(v):12.4g}")
    plot_summary(result, ok, mkeys, kind)
    return "\n".join(lines)


def plot_summary(result: SweepResult, ok: list[dict], mkeys: list[str], kind: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = sorted({k for r in ok for k in r["settings"] if isinstance(r["settings"][k], (int, float))})
    show = [k for k in mkeys if not k.endswith(".max")][:6]
    if not show:
        return
    fig, axes = plt.subplots(len(show), 1, figsize=(7, 2.2 * len(show) + 0.5), squeeze=False)
    for ax, m in zip(axes[:, 0], show):
        v = np.array([r["metrics"].get(m, np.nan) for r in ok], dtype=float)
        if kind == "grid" and keys:
            x = np.array([r["settings"][keys[0]] for r in ok], dtype=float)
            order = np.argsort(x)
            ax.plot(x[order], v[order], "o-", ms=3)
            ax.set_xlabel(keys[0])
            if np.all(x > 0) and x.max() / x.min() > 20:
                ax.set_xscale("log")
        else:
            ax.hist(v[np.isfinite(v)], bins=20)
            ax.set_xlabel(m)
        ax.set_ylabel(m if kind == "grid" else "runs")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(result.out / "summary.png", dpi=100)
    plt.close(fig)
