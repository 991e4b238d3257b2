"""The study's folder: run records, the index files, the study list and the one-sweep-per-folder lock.

Every finished run is written at once (``runs/<id>.json`` with its settings and metrics, ``runs/<id>.csv`` with
its signals, ``runs/<id>.meta.json``), keyed by a hash of scenario and parsed settings (:func:`run_id`), each
file complete or absent (:mod:`scenarios.files`).  ``runs/`` is the record of what is done: ``index.jsonl`` gets
a line per run as it finishes, ``index.csv`` and ``index.parquet`` are rewritten every :data:`INDEX_EVERY_S`,
and all three are rebuilt from ``runs/`` at the start and the end of every sweep (:func:`write_index`).
``sweep.json`` lists every study run into the folder; ``.sweep.lock`` (:class:`FolderLock`) lets one sweep at a
time write into it.
"""
from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .. import files
from ..model import ScenarioError


SWEEP_VERSION = 2


#: index.csv and index.parquet are rewritten at most this often while a study runs [s] (index.jsonl per run)
INDEX_EVERY_S = 10.0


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


def study_id(name: str, ids: list[str]) -> str:
    return hashlib.sha1(json.dumps([name, sorted(ids)]).encode()).hexdigest()[:12]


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
            if not _signals_whole(runs, stem, rec.get("signal_bytes")):
                continue                     # its signals were deleted, or lost or cut in an OS crash: run it again
            found[stem] = rec
        elif found.get(stem, {}).get("status") != "ok":
            found[stem] = rec
    return found


def _signals_whole(runs: Path, stem: str, sizes) -> bool:
    """The run's CSV and meta are there, of the sizes its record gives (``signal_bytes``; a record written
    before it was kept: not empty)."""
    try:
        have = [(runs / f"{stem}{ext}").stat().st_size for ext in (".csv", ".meta.json")]
    except OSError:
        return False
    if isinstance(sizes, list) and len(sizes) == 2 and all(isinstance(n, int) for n in sizes):
        return have == sizes
    return all(n > 0 for n in have)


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


class RecordWriter:
    """The client's side: every returned run becomes ``runs/<id>.csv``, ``.meta.json`` and, last,
    ``runs/<id>.json`` (what resuming counts as done), each complete or absent; then one line is appended to
    ``index.jsonl``.  ``study``: the id of the study the records belong to."""

    def __init__(self, out: Path, study: str = ""):
        self.runs = Path(out) / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)
        self._runs = str(self.runs)
        self.study = study
        #: the ids with a ``.failed.json`` file (removed when the run succeeds), read once from the folder
        self.failed = {f[:-len(".failed.json")] for f in os.listdir(self._runs) if f.endswith(".failed.json")}
        self.jsonl_path = Path(out) / "index.jsonl"
        self.fd = os.open(self.jsonl_path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def write(self, res: dict) -> dict:
        """One run's files (:meth:`write_batch` of one)."""
        return self.write_batch([res])[0]

    def write_batch(self, results: list[dict]) -> list[dict]:
        """A batch's runs, in order: each run's signals, then the records of all of them made durable together
        (:func:`scenarios.files.write_group`: one journal commit for the batch instead of one per run, a fifth
        of the client's CPU per run), then the index lines.  A write that fails (a full disk) keeps every run
        before it whole and counted as done, and raises :class:`scenarios.files.WriteError` naming the file."""
        records, group, error = [], [], None
        try:
            for res in results:
                rec = res["record"]
                if self.study:
                    rec["study"] = self.study
                stem = os.path.join(self._runs, rec["id"])
                if rec["status"] == "ok":
                    # only the records are synced; the signals' sizes go into the record and are checked on
                    # resume, so an OS crash that loses or cuts them reruns the run
                    signals = res["csv"].encode()
                    meta = json.dumps(res["meta"], default=float).encode()
                    rec["signal_bytes"] = [len(signals), len(meta)]
                    files.write_bytes(stem + ".csv", signals, sync=False)
                    files.write_bytes(stem + ".meta.json", meta, sync=False)
                # one-line JSON: json's C encoder (an indented file takes its Python encoder, 4 times slower,
                # and the client's time is taken from the workers on a small machine); the record's text goes
                # to both its file and the index
                text = json.dumps(rec, default=float)
                # a run counts as done from its .json on
                group.append((stem + (".json" if rec["status"] == "ok" else ".failed.json"), text.encode()))
                records.append((rec, text))
        except Exception as exc:                     # noqa: BLE001 -- the runs before it are still written
            error = exc
        try:
            files.write_group(group)
        except files.WriteError as exc:
            error = exc                              # an earlier file than any failed before
            del records[exc.placed:]
        for rec, text in records:
            rid = rec["id"]
            if rec["status"] == "ok":
                if rid in self.failed:
                    try:
                        os.unlink(os.path.join(self._runs, rid) + ".failed.json")   # an earlier failure
                    except OSError:                  # gone already, or not removable: the ok record wins
                        pass
                    self.failed.discard(rid)
            else:
                self.failed.add(rid)
        done = [rec for rec, _ in records]
        try:
            for rec, text in records:
                files.append_line(self.fd, text, self.jsonl_path)
        except files.WriteError as exc:
            error = error or exc
        if error is not None:
            error.written = done                     # what the caller counts as finished
            raise error
        return done

    def close(self) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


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


def remove_stale_temporaries(out: Path) -> None:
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


def load_studies(out: Path) -> dict[str, dict]:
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


def write_studies(out: Path, studies: dict[str, dict]) -> None:
    files.write_text(Path(out) / "sweep.json", json.dumps(dict(version=SWEEP_VERSION, studies=studies), indent=1,
                                                          default=float))
