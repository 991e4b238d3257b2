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
* Refused before any worker starts: a study of more than :data:`MAX_POINTS` points, bad distributions, and
  any point that ``run`` would refuse (unknown settings or parameters, oversize runs, values that are not
  numbers), with the first bad point's reason.  See docs/faults.md.
* Feedback: a progress bar with ETA, then a summary table and plots (metric against parameter for grids,
  histograms for samples) and the throughput in runs per second.

Distributions for ``--sample``: ``uniform(a,b)``, ``normal(mu,sigma)``, ``rel(f)`` (uniform within +-f of the
scenario's default value of that key), ``choice(a|b|c)``.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import files
from ..model import ScenarioError
from .metrics import scenario_metrics  # noqa: F401 -- its home was here

SWEEP_VERSION = 2
#: most points one study may have (checked from the axis lengths or --runs, before anything is allocated);
#: at 100 runs/s this is some three hours on two cores
MAX_POINTS = 1_000_000


def normalise(settings: dict[str, Any]) -> dict[str, Any]:
    """Settings as the run parses them: a number given as text (``"0.05"``, ``".05"``, ``"0.050"``) is that
    number; other text is stripped."""
    out = {}
    for k, v in settings.items():
        if isinstance(v, str):
            text = v.strip()
            try:
                v = float(text)
            except ValueError:
                v = text
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            v = float(v)
        out[str(k).strip()] = v
    return out


def run_id(name: str, settings: dict[str, Any]) -> str:
    """Hash of the scenario and the parsed settings (:func:`normalise`): one id however a value is spelled."""
    text = json.dumps([name, sorted(normalise(settings).items())], sort_keys=True)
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
def _too_many(n: int, what: str, limit: int) -> ScenarioError:
    return ScenarioError(f"{what} gives {n:,} points, more than the limit of {limit:,} points per study "
                         f"(--max-points); split the study or use fewer points")


def parse_grid(items: list[str], max_points: int = MAX_POINTS) -> list[dict[str, float]]:
    """Points of the product of ``key=start:stop:count[:log]`` axes, refused above ``max_points`` (from the
    axis lengths, before any point is made)."""
    specs = []
    seen = set()
    for item in items:
        key, _, spec = item.partition("=")
        key = key.strip()
        parts = spec.split(":")
        if not key or len(parts) not in (3, 4):
            raise ScenarioError(f"--grid {item!r}: expected key=start:stop:count[:log]")
        if key in seen:
            raise ScenarioError(f"--grid {item!r}: {key} is given twice; give each key once")
        seen.add(key)
        try:
            a, b, n = float(parts[0]), float(parts[1]), int(parts[2])
        except ValueError:
            raise ScenarioError(f"--grid {item!r}: start, stop must be numbers and count an integer") from None
        if not (math.isfinite(a) and math.isfinite(b)):
            raise ScenarioError(f"--grid {item!r}: start and stop must be finite numbers")
        if n < 1:
            raise ScenarioError(f"--grid {item!r}: count must be >= 1")
        if n > max_points:
            raise _too_many(n, f"--grid {item!r}", max_points)
        if len(parts) == 4 and (parts[3] != "log" or a <= 0 or b <= 0):
            raise ScenarioError(f"--grid {item!r}: ':log' needs positive start and stop")
        specs.append((key, a, b, n, len(parts) == 4))
    total = math.prod(n for *_, n, _ in specs)
    if total > max_points:
        raise _too_many(total, "the grid (" + " x ".join(str(n) for *_, n, _ in specs) + ")", max_points)
    axes = [(key, [float(v) for v in (np.geomspace(a, b, n) if log else np.linspace(a, b, n))])
            for key, a, b, n, log in specs]
    points = [{}]
    for key, values in axes:
        points = [dict(p, **{key: v}) for p in points for v in values]
    return points


_DIST = re.compile(r"^(uniform|normal|rel|choice)\((.*)\)$")


def check_runs(runs, max_points: int = MAX_POINTS, what: str = "--runs") -> int:
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise ScenarioError(f"{what} {runs!r}: must be a whole number >= 1")
    if runs > max_points:
        raise _too_many(int(runs), f"{what} {runs}", max_points)
    return int(runs)


def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or not 0 <= seed < 2 ** 63:
        raise ScenarioError(f"--seed {seed!r}: must be a whole number from 0 to 2**63 - 1")
    return int(seed)


def parse_samples(items: list[str], runs: int, defaults: Callable[[str], float], seed: int = 1,
                  max_points: int = MAX_POINTS) -> list[dict]:
    """``runs`` points drawn from ``key=dist`` items; a bad distribution is a one-line ScenarioError."""
    runs = check_runs(runs, max_points)
    rng = np.random.default_rng(check_seed(seed))
    draws: dict[str, list] = {}
    for item in items:
        key, _, spec = item.partition("=")
        key = key.strip()
        m = _DIST.match(spec.strip())
        if not key or not m:
            raise ScenarioError(f"--sample {item!r}: expected key=uniform(a,b) | normal(mu,sigma) | rel(f) | "
                                "choice(a|b|...)")
        if key in draws:
            raise ScenarioError(f"--sample {item!r}: {key} is given twice; give each key once")
        kind, args = m.group(1), m.group(2)
        if kind == "choice":
            options = [a.strip() for a in args.split("|") if a.strip()]
            if not options:
                raise ScenarioError(f"--sample {item!r}: choice needs at least one option, e.g. choice(a|b)")
            draws[key] = [options[i] for i in rng.integers(0, len(options), runs)]
            continue
        try:
            nums = [float(a) for a in args.split(",")]
        except ValueError:
            raise ScenarioError(f"--sample {item!r}: arguments must be numbers") from None
        if not all(math.isfinite(x) for x in nums):
            raise ScenarioError(f"--sample {item!r}: arguments must be finite numbers")
        if kind == "uniform" and len(nums) == 2:
            if nums[0] > nums[1]:
                raise ScenarioError(f"--sample {item!r}: uniform(a,b) needs a <= b")
            draws[key] = list(rng.uniform(nums[0], nums[1], runs))
        elif kind == "normal" and len(nums) == 2:
            if nums[1] < 0:
                raise ScenarioError(f"--sample {item!r}: normal(mu,sigma) needs sigma >= 0")
            draws[key] = list(rng.normal(nums[0], nums[1], runs))
        elif kind == "rel" and len(nums) == 1:
            if not 0 <= nums[0] < 1:
                raise ScenarioError(f"--sample {item!r}: rel(f) needs 0 <= f < 1 (a fraction of the default)")
            base = defaults(key)
            if not (isinstance(base, (int, float)) and math.isfinite(base)):
                raise ScenarioError(f"--sample {item!r}: the default of {key} is {base!r}, not a number to vary")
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
        resolved = resolve_scenario(name, {})
        names = [c.name for c in resolved.system.components]
        if inst not in names:
            raise ScenarioError(f"rel() of {key!r}: unknown component {inst!r}; valid: {', '.join(names)}")
        try:
            params = component_parameters(resolved, inst)
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise ScenarioError(f"rel() of {key!r}: {inst} has no parameter defaults ({exc})") from None
        try:
            value = params[var]
        except (KeyError, TypeError, AttributeError):
            value = getattr(params, var, None)
        if value is None:
            raise ScenarioError(f"rel() of {key!r}: {inst} has no parameter {var!r}")
        return float(value)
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


def _record_problem(rec, stem: str) -> str | None:
    """Why a parsed ``runs/*.json`` is not a record this sweep wrote (``None`` if it is one)."""
    if not isinstance(rec, dict):
        return f"a JSON {type(rec).__name__}, not a record"
    missing = [k for k in ("id", "scenario", "status", "settings") if k not in rec]
    if missing:
        return "no " + ", ".join(missing)
    if not isinstance(rec["id"], str) or rec["id"] != stem:
        return f"id {rec['id']!r} is not its file name"
    if rec["status"] not in ("ok", "failed"):
        return f"status {rec['status']!r}"
    if not isinstance(rec["settings"], dict) or not isinstance(rec.get("metrics", {}), dict):
        return "settings or metrics are not a mapping"
    return None


def load_records(out: Path, warn: Callable[[str], None] | None = None) -> dict[str, dict]:
    """Every finished run in ``out/runs`` by id (``ok`` with its signals, else ``failed``; ok wins).

    A file that does not parse (cut off by hand, a foreign file) or is not a record (``null``, ``[]``,
    ``{"status": "ok"}``) is skipped with one warning naming it; the run counts as not done."""
    warn = warn or _warn
    runs = Path(out) / "runs"
    found: dict[str, dict] = {}
    for f in sorted(runs.glob("*.json")):
        if f.name.endswith(".meta.json") or files.is_temp(f):
            continue
        failed = f.name.endswith(".failed.json")
        stem = f.name[:-len(".failed.json")] if failed else f.stem
        try:
            rec = json.loads(f.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            warn(f"skipping {f}: not readable JSON ({type(exc).__name__}); its run will be done again")
            continue
        why = _record_problem(rec, stem)
        if why is None and (rec["status"] == "ok") == failed:
            why = f"status {rec['status']!r} in a {'.failed' if failed else ''}.json file"
        if why:
            warn(f"skipping {f}: {why}; its run will be done again")
            continue
        if rec["status"] == "ok":
            if not all(_nonempty(runs / f"{stem}{ext}") for ext in (".csv", ".meta.json")):
                continue                     # its signals were deleted, or lost in an OS crash: run it again
            found[stem] = rec
        elif found.get(stem, {}).get("status") != "ok":
            found[stem] = rec
    return found


def _nonempty(path: Path) -> bool:
    try:
        return path.stat().st_size > 0
    except OSError:
        return False


def _warn(text: str) -> None:
    print(f"warning: {text}", file=sys.stderr)


def load_done(out: Path) -> dict[str, dict]:
    """The finished ``ok`` runs in ``out`` by id."""
    return {k: r for k, r in load_records(out).items() if r["status"] == "ok"}


def _index_rows(records: list[dict]) -> tuple[list[str], list[dict]]:
    keys = sorted({k for r in records for k in r.get("settings", {})})
    mkeys = sorted({k for r in records for k in r.get("metrics", {})})
    cols = ["id", "scenario", "study", "status", "error"] + keys + mkeys + ["wall_s", "file"]
    rows = []
    for r in sorted(records, key=lambda r: r["id"]):
        s, m = r.get("settings", {}), r.get("metrics", {})
        row = dict(id=r["id"], scenario=r.get("scenario", ""), study=r.get("study", ""), status=r["status"],
                   error=r.get("error", ""))
        row.update({k: s.get(k) for k in keys})
        row.update({k: m.get(k) for k in mkeys})
        row.update(wall_s=r.get("wall_s"), file=f"runs/{r['id']}.csv" if r["status"] == "ok" else "")
        rows.append(row)
    return cols, rows


def _csv_text(cols, rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(cols)
    for row in rows:
        w.writerow(["" if row[c] is None else row[c] for c in cols])
    return buf.getvalue()


def write_index(out: Path, records: list[dict], jsonl: bool = True) -> None:
    """``index.csv``, ``index.parquet`` and (``jsonl``) ``index.jsonl`` of ``records``, each complete or left
    as it was (a temporary of its own, renamed over the old file)."""
    out = Path(out)
    cols, rows = _index_rows(records)
    files.write_text(out / "index.csv", _csv_text(cols, rows))
    if jsonl:
        files.write_text(out / "index.jsonl", "".join(json.dumps(r, default=float) + "\n"
                                                      for r in sorted(records, key=lambda r: r["id"])))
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
    files.write_with(out / "index.parquet", lambda t: pq.write_table(pa.table(columns), t))


class _Writer:
    """The client's side: every returned run becomes ``runs/<id>.csv``, ``.meta.json`` and, last,
    ``runs/<id>.json`` (what resuming counts as done), each complete or absent; then one line is appended to
    ``index.jsonl``.  ``study``: the id of the study the records belong to."""

    def __init__(self, out: Path, study: str = ""):
        self.runs = Path(out) / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)
        self.study = study
        self.jsonl_path = Path(out) / "index.jsonl"
        self.fd = os.open(self.jsonl_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def write(self, res: dict) -> dict:
        rec = res["record"]
        if self.study:
            rec["study"] = self.study
        rid = rec["id"]
        # one-line JSON: json's C encoder (an indented file takes its Python encoder, 4 times slower, and
        # the client's time is taken from the workers on a small machine); the record's text goes to both
        # its file and the index
        text = json.dumps(rec, default=float)
        if rec["status"] == "ok":
            # one fsync per run, the record's (3 cost 2.8 ms of the client's time per run here); the signals are
            # checked for on resume, so an OS crash that loses them reruns the run
            files.write_text(self.runs / f"{rid}.csv", res["csv"], sync=False)
            files.write_text(self.runs / f"{rid}.meta.json", json.dumps(res["meta"], default=float), sync=False)
            files.write_text(self.runs / f"{rid}.json", text)      # last: a run counts as done from here
            try:
                (self.runs / f"{rid}.failed.json").unlink()      # an earlier failure of the same run
            except FileNotFoundError:
                pass
        else:
            files.write_text(self.runs / f"{rid}.failed.json", text)
        files.append_line(self.fd, text, self.jsonl_path)
        return rec

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


class SweepInterrupted(files.Interrupted):
    """Ctrl-C or SIGTERM during a sweep: what finished is on disk, running the same sweep again resumes."""


class SweepWriteError(Exception):
    """A result file of a sweep could not be written (a full disk); what finished before is kept."""


# --- one sweep per folder ----------------------------------------------------------------------------------
LOCK_NAME = ".sweep.lock"


class FolderLock:
    """An exclusive ``flock`` on ``out/.sweep.lock`` (which holds the owner's pid): a second sweep into the same
    folder is refused at once.  The kernel drops the lock when its process ends, however it ends."""

    def __init__(self, out: Path):
        self.path = Path(out) / LOCK_NAME
        self.fd = None

    def __enter__(self) -> "FolderLock":
        import fcntl

        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            try:
                pid = os.read(fd, 64).decode(errors="replace").strip() or "unknown"
            finally:
                os.close(fd)
            raise ScenarioError(f"another sweep (pid {pid}) is writing into {self.path.parent}; wait for it to end "
                                "or use another --out") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        self.fd = fd
        return self

    def __exit__(self, *exc) -> bool:
        if self.fd is not None:
            os.close(self.fd)                # closing releases the lock
            self.fd = None
        return False


def _remove_stale_temporaries(out: Path) -> None:
    """Temporaries of processes that no longer run (a kill before their rename)."""
    for folder in (out, out / "runs"):
        for f in folder.glob(".*.tmp"):
            parts = f.name.rsplit(".", 3)
            try:
                pid = int(parts[-3])
                os.kill(pid, 0)
                if pid != os.getpid():
                    continue                 # its process still runs (a `run` writing into the same folder)
            except (ValueError, IndexError, ProcessLookupError):
                pass
            except PermissionError:
                continue
            try:
                f.unlink()
            except OSError:
                pass


# --- studies in one folder -------------------------------------------------------------------------------------
def study_id(name: str, ids: list[str]) -> str:
    return hashlib.sha1(json.dumps([name, sorted(ids)]).encode()).hexdigest()[:12]


def _load_studies(out: Path) -> dict[str, dict]:
    path = Path(out) / "sweep.json"
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        _warn(f"{path} is not readable JSON; it is written again with this study only")
        return {}
    if isinstance(data, dict) and isinstance(data.get("studies"), dict):
        return {k: v for k, v in data["studies"].items() if isinstance(v, dict)}
    if isinstance(data, dict) and data.get("version") == 1 and "scenario" in data:     # one study (version 1)
        ids = [run_id(data["scenario"], p) for p in data.get("points", []) if isinstance(p, dict)]
        return {study_id(data["scenario"], ids): dict(scenario=data["scenario"], label=data["scenario"],
                                                      points=data.get("points", []), status="unknown")}
    _warn(f"{path} is not a sweep description; it is written again with this study only")
    return {}


def _write_studies(out: Path, studies: dict[str, dict]) -> None:
    files.write_text(Path(out) / "sweep.json", json.dumps(dict(version=SWEEP_VERSION, studies=studies), indent=1,
                                                          default=float))


def make_client(workers: int | None, scheduler: str | None):
    """A client of the given scheduler (one-line error if it does not answer as a Dask scheduler within
    :data:`SCHEDULER_TIMEOUT_S`) or of a new local cluster of ``workers`` processes.

    The local cluster's processes start with SIGINT blocked: a terminal's Ctrl-C goes to the whole process
    group, and the client alone handles it (it cancels the work and closes the cluster); a Ctrl-C while the
    cluster starts waits until it is up, then stops the study the same way."""
    import signal
    import threading

    if scheduler:
        check_scheduler(scheduler)
        _probe_scheduler(scheduler)
        from dask.distributed import Client
        try:
            return Client(scheduler, timeout=SCHEDULER_TIMEOUT_S), None
        except (OSError, TimeoutError) as exc:
            raise ScenarioError(f"cannot reach the Dask scheduler at {scheduler} within {SCHEDULER_TIMEOUT_S:g} s "
                                f"({type(exc).__name__})") from None
    n = check_workers(workers) if workers is not None else (os.cpu_count() or 1)
    import logging
    import warnings

    main = threading.current_thread() is threading.main_thread()
    previous = None
    if main:
        # multiprocessing's resource tracker, started on first use, unblocks SIGINT in the thread that starts it
        # (and so in every thread made after): start it before the mask below
        from multiprocessing import resource_tracker

        resource_tracker.ensure_running()
        # the worker processes start with SIGINT ignored (an ignored signal stays ignored across exec, and
        # Python then installs no KeyboardInterrupt handler); blocked as well in this thread, a Ctrl-C meanwhile
        # is kept pending (Linux does not discard a blocked signal) and reaches the client's handler below
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        from dask.distributed import Client, LocalCluster

        # failed runs are reported in the index and the summary; keep the workers' own tracebacks out of the
        # console, and the scheduler's "port 8787 is already in use" (a second local cluster) too
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   silence_logs=logging.CRITICAL,
                                   preload=["scenarios.tools.preload", "scenarios.tools.local_worker"])
        return Client(cluster), cluster
    finally:
        if main:
            signal.signal(signal.SIGINT, previous if previous is not None else signal.default_int_handler)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


#: most local worker processes one sweep starts
MAX_WORKERS = 256
_ADDRESS = re.compile(r"^(?:(tcp|tls|ws|wss|ucx)://)?(\[[0-9a-fA-F:.]+\]|[A-Za-z0-9][A-Za-z0-9.-]*):([0-9]{1,5})$")


def check_workers(workers) -> int:
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or not 1 <= workers <= MAX_WORKERS:
        raise ScenarioError(f"--workers {workers!r}: must be a whole number from 1 to {MAX_WORKERS}")
    return int(workers)


def check_scheduler(address: str) -> str:
    m = _ADDRESS.match(address.strip()) if isinstance(address, str) else None
    if not m or not 0 < int(m.group(3)) < 65536:
        raise ScenarioError(f"--scheduler {address!r}: expected an address like tcp://host:8786")
    return address


def _probe_scheduler(address: str) -> None:
    """Connect and shake hands with the scheduler within :data:`SCHEDULER_TIMEOUT_S` (a port that accepts but
    never speaks Dask otherwise hangs the client's connect far longer)."""
    import asyncio
    import threading

    from distributed.comm import connect

    outcome: list = []

    async def probe():
        comm = await asyncio.wait_for(connect(address, timeout=SCHEDULER_TIMEOUT_S), SCHEDULER_TIMEOUT_S)
        await comm.close()

    def work():
        try:
            asyncio.run(probe())
            outcome.append(None)
        except BaseException as exc:     # noqa: BLE001 -- reported below as one line
            outcome.append(exc)

    t = threading.Thread(target=work, daemon=True, name="scheduler probe")
    t.start()
    t.join(SCHEDULER_TIMEOUT_S + 2)
    exc = outcome[0] if outcome else TimeoutError()
    if exc is not None:
        raise ScenarioError(f"cannot reach the Dask scheduler at {address} within {SCHEDULER_TIMEOUT_S:g} s "
                            f"({type(exc).__name__})") from None


def check_fmu(path: Path) -> None:
    """A one-line ScenarioError naming ``path`` if it is not a readable FMU (a zip with a model description)."""
    import zipfile

    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            bad = z.testzip()
            if bad is not None:
                raise ScenarioError(f"invalid FMU {path}: {bad} inside it is damaged (CRC); build it again "
                                    "with: python build_fmus.py")
            if "modelDescription.xml" not in z.namelist():
                raise ScenarioError(f"invalid FMU {path}: no modelDescription.xml in it")
        from fmpy import read_model_description
        read_model_description(str(path), validate=False)
    except ScenarioError:
        raise
    except (zipfile.BadZipFile, EOFError) as exc:
        raise ScenarioError(f"invalid FMU {path}: not a complete zip file ({exc}); build it again with: "
                            "python build_fmus.py") from None
    except OSError as exc:
        raise ScenarioError(f"cannot read FMU {path}: {exc.strerror or exc}") from None
    except Exception as exc:             # noqa: BLE001 -- a foreign or damaged model description
        raise ScenarioError(f"invalid FMU {path}: {type(exc).__name__}: {str(exc)[:200]}") from None


def check_fmus(name: str, fmu_dir: Path) -> list[str]:
    """The FMU names scenario ``name`` uses, each one checked on this machine (missing or damaged: one line
    naming the user's file)."""
    from ..catalogue import resolve_scenario

    names = sorted({c.fmu for c in resolve_scenario(name, {}).system.components})
    missing = [n for n in names if not (fmu_dir / f"{n}.fmu").exists()]
    if missing:
        raise ScenarioError(f"missing FMU {fmu_dir / (missing[0] + '.fmu')}; build it with: python build_fmus.py")
    for n in names:
        check_fmu(fmu_dir / f"{n}.fmu")
    return names


def fmu_blobs(name: str, fmu_dir: Path) -> dict[str, bytes]:
    """The bytes of the FMUs scenario ``name`` uses, to ship to the workers (each checked here first)."""
    return {n: (fmu_dir / f"{n}.fmu").read_bytes() for n in check_fmus(name, Path(fmu_dir))}


# --- every point checked before any worker starts ---------------------------------------------------------------
def _describe(point: dict, limit: int = 4) -> str:
    items = [f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}" for k, v in point.items()]
    return ", ".join(items[:limit]) + (", ..." if len(items) > limit else "")


def check_points(name: str, points: list[dict], fmu_dir: Path) -> None:
    """Refuse the study if any point is one ``run`` would refuse, naming the first bad point and its reason.

    ``run`` resolves the settings (names, choices, numbers), checks the experiment (finite times, at most
    ``MAX_STEPS`` steps and ``MAX_ROWS`` rows) and sets up the master (every instance parameter and output
    exists in its FMU).  Here the same checks run once per distinct shape of point -- its keys, its text and
    choice values, its experiment values -- and every number is checked to be finite, so a million-point
    sample costs seconds, not a master set-up per point.  Bad physical values (a zero mass) are the FMU's to
    refuse at initialisation: such a run fails and is recorded, as ``run`` would fail it."""
    import copy

    from ..catalogue import EXPERIMENT_KEYS, load_scenario, resolve_scenario
    from ..hooks import check_hooks
    from ..master import Master, check_experiment

    scenario = load_scenario(name)
    check_hooks(scenario)                               # a hook that cannot be imported fails every run
    choice_keys = {k for k, p in scenario.parameters.items() if p.choices}
    timing = set(EXPERIMENT_KEYS)

    def is_timing(k: str, v) -> bool:
        return (k in timing or k.endswith(".step")) and isinstance(v, float)

    def shape(p: dict) -> tuple:
        return tuple(sorted((k, None if (isinstance(v, float) and k not in choice_keys) else str(v))
                            for k, v in p.items()))

    base = None
    bad: list[tuple[int, str]] = []
    checked: dict[tuple, str | None] = {}
    timed: dict[tuple, str | None] = {}
    for i, p in enumerate(points):
        why = next((f"{k} = {v} is not a finite number" for k, v in p.items()
                    if isinstance(v, float) and not math.isfinite(v)), None)
        if why is None:
            key = shape(p)
            if key not in checked:                      # names, choices, text values, the master's set-up
                checked[key] = _check_one(name, p, fmu_dir, resolve_scenario, Master, check_experiment)
            why = checked[key]
        if why is None:
            tkey = tuple(sorted((k, v) for k, v in p.items() if is_timing(k, v)))
            if tkey and tkey not in timed:               # this point's own times and steps
                if base is None:
                    base = resolve_scenario(name, {}).experiment
                e = copy.copy(base)
                e.steps = dict(base.steps)
                for k, v in tkey:
                    if k.endswith(".step"):
                        e.steps[k.split(".", 1)[0]] = v
                    else:
                        setattr(e, k, v)
                try:
                    check_experiment(e)
                    timed[tkey] = None
                except ScenarioError as exc:
                    timed[tkey] = str(exc)
            why = timed.get(tkey) if tkey else None
        if why:
            bad.append((i, why))
    if bad:
        i, why = bad[0]
        raise ScenarioError(f"{len(bad):,} of {len(points):,} points would fail before running; the first, point "
                            f"{i + 1} ({_describe(points[i])}): {why}")


def _check_one(name, point, fmu_dir, resolve_scenario, Master, check_experiment) -> str | None:
    from components.parameters import ParameterError

    try:
        resolved = resolve_scenario(name, point)
        check_experiment(resolved.experiment)
        master = Master(resolved.system, resolved.experiment, Path(fmu_dir), resolved.coupling)
        master._finish()
    except (ScenarioError, ParameterError) as exc:
        return str(exc)
    return None


def _batches(points: list[dict], n_workers: int) -> list[list[dict]]:
    """Several runs per task (fewer round trips for short runs), still 8 tasks per worker for balance.

    Shrinking batches towards the end (guided self-scheduling) was tried and was slower (62-70 against
    84-99 runs/s for 200 runs of 0.02 s): each task's result waits for a scheduler round trip through the
    busy client process before the worker gets its next task."""
    size = max(1, min(50, math.ceil(len(points) / (8 * max(1, n_workers)))))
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
        raise _too_many(len(points), "the study", max_points)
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
        _remove_stale_temporaries(out)
        records = load_records(out)
        studies = _load_studies(out)
        studies[sid] = dict(scenario=name, label=label or name, n_points=len(points), status="running",
                            started=time.strftime("%Y-%m-%dT%H:%M:%S%z"), points=points)
        _write_studies(out, studies)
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
                _write_studies(out, studies)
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
    writer = _Writer(out, sid)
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
                _close_quietly(client, cluster)


def _close_quietly(client, cluster) -> None:
    """Close the client and a cluster of one's own without their shutdown chatter on the console."""
    import contextlib

    with contextlib.redirect_stderr(io.StringIO()):
        try:
            client.close()
        finally:
            if cluster is not None:
                cluster.close()


#: how often the client looks at Ctrl-C while it waits for the next batch [s]
POLL_S = 0.05


def _completed(futures, stop):
    """The futures as they finish (``as_completed`` copies the keys, and each one is dropped here once handed
    over, so no list keeps the workers' results alive); KeyboardInterrupt as soon as Ctrl-C was pressed."""
    from dask.distributed import as_completed

    pending = as_completed(futures)
    done = []
    while done or not pending.is_empty():
        if stop is not None and stop.pressed:
            raise KeyboardInterrupt
        if not done:
            done = pending.next_batch(block=False)
            if not done:
                time.sleep(POLL_S)
            continue
        yield done.pop(0)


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


def _collect(name, futures, writer, result, bar, stop, records) -> None:
    """Write every batch's runs as it comes back (and the index at most every :data:`INDEX_EVERY_S`)."""
    last_index = time.perf_counter()
    for fut in _completed(futures, stop):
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
        for res in payload["results"]:
            rec = writer.write(res)
            records[rec["id"]] = rec
            result.records.append(rec)
            result.failed += rec["status"] != "ok"
            result.new_runs += 1
        if payload["worker"]:
            result.note_worker(payload["worker"])
        if bar:
            bar.advance(len(batch))
        if time.perf_counter() - last_index > INDEX_EVERY_S:
            write_index(writer.runs.parent, list(records.values()), jsonl=False)
            last_index = time.perf_counter()


# --- summary ----------------------------------------------------------------------------------------------
def summarize(result: SweepResult, kind: str) -> str:
    ok = [r for r in result.records if r["status"] == "ok"]
    lines = [f"{len(result.records)} runs: {len(ok)} ok, {result.failed} failed, {result.skipped} already done; "
             f"{result.new_runs} new in {result.wall_s:.1f} s = {result.runs_per_s:.2f} runs/s", result.memory_line()]
    bad = [r for r in result.records if r["status"] != "ok"]
    if bad:
        lines.insert(1, f"first failure, {bad[0]['id']} ({_describe(bad[0]['settings'])}): {bad[0].get('error', '')} "
                        f"(every failure's reason is in {result.out / 'index.csv'})")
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
    files.write_with(result.out / "summary.png", lambda t: fig.savefig(t, dpi=100, format="png"))
    plt.close(fig)
