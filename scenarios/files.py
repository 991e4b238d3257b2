"""Files that are either complete or absent, and Ctrl-C / SIGTERM as a flag.

Every result file is written under a temporary name of its own in the same folder
(``.NAME.<pid>.<random>.tmp``), flushed to disk (``fsync``) and renamed over its final name
(``os.replace``, atomic on POSIX): a kill, a full disk or a second process never leaves a cut-off
file under a final name, and two processes never share a temporary name.  A failed write removes its
temporary and raises :class:`WriteError`, which names the final file.
"""
from __future__ import annotations

import os
import secrets
import signal
import threading
from pathlib import Path
from typing import Callable, Iterable

#: test hook: a callable run before every write with the final path (raise OSError(ENOSPC) to simulate a full
#: disk); the fault-injection tests set it in-process, or through HYDROSERVO_FAULT_ENOSPC_AFTER (see below)
BEFORE_WRITE: Callable[[Path], None] | None = None


class WriteError(OSError):
    """A result file could not be written (full disk, quota, permissions); ``filename`` is the final name."""


def temp_name(path: Path) -> Path:
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")


def is_temp(path: Path) -> bool:
    return path.name.startswith(".") and path.name.endswith(".tmp")


def _env_fault(path: Path) -> None:
    """``HYDROSERVO_FAULT_ENOSPC_AFTER=N``: the (N+1)-th write of this process fails with ENOSPC (tests only:
    a full disk in a subprocess where no small file system can be mounted)."""
    global _WRITES
    limit = os.environ.get("HYDROSERVO_FAULT_ENOSPC_AFTER")
    if limit is None:
        return
    _WRITES += 1
    if _WRITES > int(limit):
        import errno

        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))


_WRITES = 0


#: ``HYDROSERVO_FSYNC=0`` skips the fsync (a disk where it is slow; a kill still loses nothing, an OS crash may)
FSYNC = os.environ.get("HYDROSERVO_FSYNC", "1") != "0"


def prepare(path: Path, write: Callable[[Path], None], sync: bool = True) -> Path:
    """Write ``path``'s new content to a temporary of its own with ``write(tmp)`` and (``sync``) fsync it;
    return the temporary (not yet in place: :func:`commit` it, alone or together with others).

    Without ``sync`` the file survives a killed process (the data are in the page cache) but perhaps not an OS
    crash; a sweep syncs only each run's record and checks the others on resume."""
    path = Path(path)
    tmp = temp_name(path)
    try:
        _env_fault(path)
        if BEFORE_WRITE is not None:
            BEFORE_WRITE(path)
        write(tmp)
        if sync and FSYNC:
            fd = os.open(tmp, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)
    except OSError as exc:
        _remove(tmp)
        raise WriteError(exc.errno, exc.strerror or str(exc), str(path)) from None
    except BaseException:
        _remove(tmp)
        raise
    return tmp


def commit(pairs: Iterable[tuple[Path, Path]]) -> None:
    """Rename every prepared temporary over its final name."""
    for tmp, path in pairs:
        os.replace(tmp, path)


def discard(tmps: Iterable[Path]) -> None:
    for tmp in tmps:
        _remove(tmp)


def _remove(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass


def write_text(path: Path, text: str, sync: bool = True) -> None:
    """``path`` with ``text``, complete or not at all."""
    path = Path(path)
    tmp = prepare(path, lambda t: t.write_text(text), sync)
    os.replace(tmp, path)


def write_bytes(path: str, data: bytes, sync: bool = True) -> None:
    """``path`` (a string) with ``data``, complete or not at all: :func:`write_text` in plain system calls, for
    the small files a sweep's client writes for every run (pathlib and a text layer were half its time); a
    group of one (:func:`write_group`)."""
    write_group([(path, data)], sync)


def _temporary(path: str) -> tuple[int, str]:
    """A new temporary of ``path``'s in its folder, open for writing, and its name (the test hooks run first);
    whatever fails, nothing is left behind."""
    head, name = os.path.split(path)
    tmp = os.path.join(head, f".{name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    try:
        _env_fault(Path(path))
        if BEFORE_WRITE is not None:
            BEFORE_WRITE(Path(path))
        return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644), tmp
    except BaseException:                            # an interrupt as the open returned: the file may exist
        _remove(tmp)
        raise


def _write_all(fd: int, data: bytes) -> None:
    view, done = memoryview(data), 0
    while done < len(data):
        done += os.write(fd, view[done:])


def write_group(items: list[tuple[str, bytes]], sync: bool = True) -> None:
    """Every ``(path, data)`` (``path`` a string) complete or absent, made durable together: every temporary is
    written, then each is fsynced, then each is renamed into place, in order.

    Each file still gets its own ``fsync``, so the promise is the one :func:`write_bytes` makes on any file
    system; but the first ``fsync`` commits the journal for all of them, and the others find little left to do
    (a sweep batch of 25 records: 0.26-0.30 ms of CPU per file against 1.5-1.7 ms with a write-fsync-rename
    each, on this machine's ext4).  A failure at item ``k`` puts the items before it in place and none of the
    others, then raises :class:`WriteError` naming item ``k``, with ``placed``: how many items are in place (the
    first ones)."""
    staged: list[tuple[int | None, str, str]] = []      # (descriptor, temporary, final name)
    failed: WriteError | None = None
    placed = 0
    try:
        for path, data in items:
            try:
                fd, tmp = _temporary(path)
            except OSError as exc:
                failed = WriteError(exc.errno, exc.strerror or str(exc), path)
                break
            try:
                _write_all(fd, data)
            except OSError as exc:
                failed = WriteError(exc.errno, exc.strerror or str(exc), path)
                _close_and_remove((fd, tmp, path))   # the item that failed is not put in place
                break
            except BaseException:
                _close_and_remove((fd, tmp, path))
                raise
            staged.append((fd, tmp, path))
        synced = sync and FSYNC
        for i, (fd, tmp, path) in enumerate(staged):
            try:
                if synced:
                    os.fsync(fd)
                staged[i] = (None, tmp, path)
                try:
                    os.close(fd)
                except OSError:
                    if not synced:                   # a write-back error only a close reports (NFS)
                        raise
            except OSError as exc:
                failed = WriteError(exc.errno, exc.strerror or str(exc), path)
                for rest in staged[i:]:
                    _close_and_remove(rest)
                del staged[i:]
                break
        while staged:
            _, tmp, path = staged[0]
            try:
                os.replace(tmp, path)
            except OSError as exc:                   # the first file not in place: the one the error names
                failed = WriteError(exc.errno, exc.strerror or str(exc), path)
                break
            staged.pop(0)
            placed += 1
    finally:
        for rest in staged:                          # not put in place (a failed rename, an exception)
            _close_and_remove(rest)
    if failed is not None:
        failed.placed = placed
        raise failed


def _close_and_remove(item: tuple[int | None, str, str]) -> None:
    fd, tmp, _ = item
    if fd is not None:
        try:
            os.close(fd)
        except OSError:
            pass
    _remove(tmp)


def write_with(path: Path, write: Callable[[Path], None]) -> None:
    """``path`` written by ``write(tmp)`` (a savefig, a parquet writer), complete or not at all."""
    path = Path(path)
    os.replace(prepare(path, write), path)


def append_line(fd: int, text: str, path: Path) -> None:
    """One line appended to the ``O_APPEND`` descriptor ``fd`` in one ``write`` (a killed process never
    leaves half a line); a write that fails part-way (a full disk) is cut back to the line before it."""
    data = (text + "\n").encode()
    size = None
    try:
        size = os.fstat(fd).st_size
        _env_fault(Path(path))
        if BEFORE_WRITE is not None:
            BEFORE_WRITE(Path(path))
        done = 0
        while done < len(data):
            done += os.write(fd, data[done:])
    except OSError as exc:
        if size is not None:
            try:
                os.ftruncate(fd, size)
            except OSError:
                pass
        raise WriteError(exc.errno, exc.strerror or str(exc), str(path)) from None


class StopFlag:
    """SIGINT (Ctrl-C) and SIGTERM (a batch scheduler, ``timeout``, ``kill``) as a flag the work loop polls,
    instead of a KeyboardInterrupt raised wherever the main thread happens to be -- inside an FMU's own
    Python, where it comes back as a failed FMU call, or in a garbage-collector callback, where Python drops
    it.  A second signal while the first is not yet handled raises KeyboardInterrupt (a loop that does not
    poll can still be stopped).  Outside the main thread it installs nothing."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, signals: tuple[int, ...] | None = None):
        if signals is not None:
            self.SIGNALS = tuple(signals)
        self._pressed = False
        self._signum: int | None = None
        self._outer: StopFlag | None = None
        self._previous: dict[int, object] = {}

    def __enter__(self) -> "StopFlag":
        if threading.current_thread() is threading.main_thread():
            for s in self.SIGNALS:
                self._previous[s] = prev = signal.signal(s, self._press)
                owner = getattr(prev, "__self__", None)
                if isinstance(owner, StopFlag):
                    self._outer = owner          # nested: a signal the outer flag took counts here too
        return self

    @property
    def pressed(self) -> bool:
        return self._pressed or (self._outer is not None and self._outer.pressed)

    @property
    def signum(self) -> int | None:
        return self._signum if self._pressed else (self._outer.signum if self._outer is not None else None)

    def _press(self, signum, frame) -> None:
        if self.pressed:
            raise KeyboardInterrupt
        self._pressed, self._signum = True, signum

    @property
    def name(self) -> str:
        return "SIGTERM" if self.signum == signal.SIGTERM else "Ctrl-C"

    def __exit__(self, *exc) -> bool:
        for s, prev in self._previous.items():
            # a handler installed outside Python reads as None: put Python's default back then
            signal.signal(s, prev if prev is not None else
                          (signal.default_int_handler if s == signal.SIGINT else signal.SIG_DFL))
        self._previous.clear()
        return False


class Interrupted(Exception):
    """Ctrl-C or SIGTERM stopped a command after it had written what it finished (exit status 130)."""
