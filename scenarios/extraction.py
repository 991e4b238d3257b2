"""Where the master unpacks FMUs, and how those folders go away.

Every FMU the master loads is extracted once per process (:class:`scenarios.instances.FMUFile`). The folders
live in one directory per process, ``<tmp>/hydroservo-fmus-<uid>/<host>-<pid>-<random>/``, which the process
holds an exclusive ``flock`` on (``.lock`` inside it) for as long as it runs, and removes when it ends normally
(a ``multiprocessing`` finalizer: it runs at interpreter exit after non-daemon child processes were joined,
and it is what a Dask worker or any other ``multiprocessing`` child runs instead of ``atexit``). A process
killed outright cannot clean up after itself, so the first extraction in a process also removes every folder
whose lock nobody holds: the kernel drops a lock with its last holder, whatever PID namespace or host the
holder lives in, so a live process's folder is never taken for a dead one. Deleting the folder of a loaded
FMU is safe on POSIX (the shared library stays mapped); nothing is instantiated after the exit handlers run.

The parent ``hydroservo-fmus-<uid>`` must be this user's own directory and not a symlink (its mode is set to
0700 if it is not already): on a shared ``/tmp`` another user could otherwise create it first and swap a
folder whose libraries a host later loads. If it is someone else's, the process uses a private temporary
directory of its own and removes no one else's folders.
"""
from __future__ import annotations

import fcntl
import multiprocessing.util
import os
import shutil
import socket
import stat
import tempfile
import threading
import time
from pathlib import Path

from fmpy import extract

_lock = threading.Lock()
_process_dir: Path | None = None
_owner_pid: int | None = None
_lock_fd: int | None = None
LOCK_FILE = ".lock"
#: a folder younger than this without its lock file may be one another process is making right now
YOUNG_S = 60.0


def root() -> Path:
    """The parent of every process's extraction folder (per user, under the system temporary directory)."""
    uid = os.getuid() if hasattr(os, "getuid") else "user"
    return Path(tempfile.gettempdir()) / f"hydroservo-fmus-{uid}"


def _host() -> str:
    return socket.gethostname().replace("-", "_") or "host"


def _private_root(parent: Path) -> bool:
    """Make ``parent`` (mode 0700) if it is missing; True if it is this user's own directory, no symlink,
    closed to group and others."""
    try:
        os.mkdir(parent, 0o700)
    except FileExistsError:
        pass
    except OSError:
        return False
    try:
        st = os.lstat(parent)
        uid = os.getuid() if hasattr(os, "getuid") else st.st_uid
        if stat.S_ISDIR(st.st_mode) and st.st_uid == uid and st.st_mode & 0o077:
            os.chmod(parent, 0o700)             # ours, but opened by a umask (or an older version): close it
            st = os.lstat(parent)
    except OSError:
        return False
    return stat.S_ISDIR(st.st_mode) and st.st_uid == uid and (st.st_mode & 0o077) == 0


def remove_stale(parent: Path | None = None) -> list[Path]:
    """Remove the extraction folders under ``parent`` that no live process holds; return what was removed.

    Only folders named as this module names them (``<host>-<pid>-<random>``) are looked at; one without its
    lock file is left alone while it is younger than :data:`YOUNG_S` (its process may be creating it)."""
    parent = parent or root()
    removed = []
    try:
        entries = list(parent.iterdir())
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for entry in entries:
        parts = entry.name.split("-")
        if len(parts) != 3 or not parts[1].isdigit() or entry == _process_dir or not entry.is_dir():
            continue
        try:
            fd = os.open(entry / LOCK_FILE, os.O_RDWR)
        except FileNotFoundError:
            try:
                if time.time() - entry.stat().st_mtime > YOUNG_S:
                    shutil.rmtree(entry, ignore_errors=True)
                    removed.append(entry)
            except OSError:
                pass
            continue
        except OSError:
            continue
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:               # held: its process is alive
            os.close(fd)
            continue
        try:
            shutil.rmtree(entry, ignore_errors=True)
            removed.append(entry)
        finally:
            os.close(fd)
    return removed


def _remove_process_dir() -> None:
    global _process_dir, _lock_fd
    with _lock:
        if _process_dir is not None and _owner_pid == os.getpid():
            shutil.rmtree(_process_dir, ignore_errors=True)
            if _lock_fd is not None:
                os.close(_lock_fd)
                _lock_fd = None
        _process_dir = None


def _make_process_dir() -> Path:
    parent = root()
    if not _private_root(parent):              # not ours to share: a private folder, no clean-up of others
        return Path(tempfile.mkdtemp(prefix=f"hydroservo-fmus-{_host()}-{os.getpid()}-"))
    remove_stale(parent)
    return Path(tempfile.mkdtemp(prefix=f"{_host()}-{os.getpid()}-", dir=parent))


def process_dir() -> Path:
    """This process's extraction folder, made, locked and given its exit handler on first use. A forked child
    gets a folder of its own (the lock it inherits keeps its parent's folder alive while it runs)."""
    global _process_dir, _owner_pid, _lock_fd
    with _lock:
        if _process_dir is None or _owner_pid != os.getpid():
            folder = _make_process_dir()
            fd = os.open(folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o600)
            fcntl.flock(fd, fcntl.LOCK_EX)       # new and ours: never contended
            _process_dir, _owner_pid, _lock_fd = folder, os.getpid(), fd
            # exitpriority < 0: after multiprocessing has joined the non-daemon children at exit
            multiprocessing.util.Finalize(None, _remove_process_dir, exitpriority=-1)
        return _process_dir


def extract_fmu(path: Path) -> str:
    """Unpack the FMU at ``path`` into a new folder of this process's extraction folder; return its path."""
    target = Path(tempfile.mkdtemp(prefix=f"{path.stem}_", dir=process_dir()))
    return str(extract(str(path), unzipdir=str(target)))
