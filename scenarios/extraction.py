"""Where the master unpacks FMUs, and how those folders go away.

Every FMU the master loads is extracted once per process (:class:`scenarios.instances.FMUFile`). The folders
live in one directory per process, ``<tmp>/hydroservo-fmus-<uid>/<host>-<pid>-<random>/``, removed when the
process ends normally (``atexit``, and ``multiprocessing``'s finalizers, which are what a Dask worker or any
other ``multiprocessing`` child runs instead of ``atexit``). A process killed outright cannot clean up after
itself, so the first extraction in a process also removes the folders of this host's processes that no longer
exist. Deleting the folder of a loaded FMU is safe on POSIX (the shared library stays mapped); nothing is
instantiated after the exit handlers run.
"""
from __future__ import annotations

import atexit
import multiprocessing.util
import os
import shutil
import socket
import tempfile
import threading
from pathlib import Path

from fmpy import extract

_lock = threading.Lock()
_process_dir: Path | None = None
_owner_pid: int | None = None


def root() -> Path:
    """The parent of every process's extraction folder (per user, under the system temporary directory)."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"hydroservo-fmus-{uid}"


def _host() -> str:
    return socket.gethostname().replace("-", "_") or "host"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:           # someone else's process: alive
        return True
    return True


def remove_stale(parent: Path | None = None) -> list[Path]:
    """Remove the extraction folders of this host's processes that have ended; return what was removed."""
    parent = parent or root()
    removed = []
    host = _host()
    try:
        entries = list(parent.iterdir())
    except FileNotFoundError:
        return removed
    for entry in entries:
        parts = entry.name.split("-")
        if len(parts) != 3 or parts[0] != host or not parts[1].isdigit():
            continue
        pid = int(parts[1])
        if pid == os.getpid() or _alive(pid):
            continue
        shutil.rmtree(entry, ignore_errors=True)
        removed.append(entry)
    return removed


def _remove_process_dir() -> None:
    global _process_dir
    with _lock:
        if _process_dir is not None and _owner_pid == os.getpid():
            shutil.rmtree(_process_dir, ignore_errors=True)
        _process_dir = None


def process_dir() -> Path:
    """This process's extraction folder, made (and the exit handlers registered) on first use. A forked child
    gets a folder of its own: its parent removes the inherited one."""
    global _process_dir, _owner_pid
    with _lock:
        if _process_dir is None or _owner_pid != os.getpid():
            parent = root()
            parent.mkdir(parents=True, exist_ok=True)
            remove_stale(parent)
            _process_dir = Path(tempfile.mkdtemp(prefix=f"{_host()}-{os.getpid()}-", dir=parent))
            _owner_pid = os.getpid()
            atexit.register(_remove_process_dir)
            multiprocessing.util.Finalize(None, _remove_process_dir, exitpriority=0)
        return _process_dir


def extract_fmu(path: Path) -> str:
    """Unpack the FMU at ``path`` into a new folder of this process's extraction folder; return its path."""
    target = Path(tempfile.mkdtemp(prefix=f"{path.stem}_", dir=process_dir()))
    return str(extract(str(path), unzipdir=str(target)))
