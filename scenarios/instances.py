"""FMU instances for the master: FMI 2.0 and FMI 3.0 co-simulation FMUs behind one small interface.

The master (:mod:`scenarios.master`) sees an :class:`Instance` with the same calls whatever the FMU's
edition, which it reads from the FMU's modelDescription.xml (``fmiVersion``): FMPy's ``FMU2Slave``
or ``FMU3Slave`` underneath, the FMI 2.0 names (``fmi2SetReal`` ...) or the FMI 3.0 ones
(``fmi3SetFloat64`` ...) for the three calls of the step loop, bound once as raw C functions with
the FMI 2.0 argument lists.  :class:`InstancePool` keeps instances between runs in one process.
"""
from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Callable

from fmpy import read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

from .extraction import extract_fmu
from .model import ScenarioError

STATUS_LABELS = ["ok", "warning", "discard", "error", "fatal", "pending"]

_libc = ctypes.CDLL(None)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = [ctypes.c_size_t, ctypes.c_size_t]
_libc.free.argtypes = [ctypes.c_void_p]


class FMUFile:
    """A model description and its extraction directory, shared by all instances in the process (the folder
    is removed when the process ends: :mod:`scenarios.extraction`)."""

    _cache: dict[Path, "FMUFile"] = {}
    #: the path as the caller spelled it -> its file: one stat per lookup instead of a resolve (a stat per
    #: component of the path) and a stat, for every FMU of every run
    _by_name: dict[str, "FMUFile"] = {}

    def __init__(self, path: Path):
        self.path = path
        self.identity = _identity(os.stat(path))
        self.md = read_model_description(str(path), validate=False)
        self.fmi_version = int(str(self.md.fmiVersion).split(".")[0])
        if self.fmi_version not in (2, 3) or self.md.coSimulation is None:
            raise ScenarioError(f"{path} is an FMI {self.md.fmiVersion} FMU without co-simulation; "
                                "the master runs FMI 2.0 and 3.0 co-simulation FMUs")
        self.dir = extract_fmu(path)
        self.vars = {v.name: v for v in self.md.modelVariables}
        #: the names of the outputs, in the model description's order (the master's plan reads them every run)
        self.output_names = [v.name for v in self.md.modelVariables if v.causality == "output"]

    @classmethod
    def get(cls, path: Path) -> "FMUFile":
        """The file at ``path``, read and extracted once per process, and again when the file at that path is
        another one (device, inode, modification or change time or size changed: a rebuilt or replaced FMU)."""
        name = os.fspath(path)
        identity = _identity(os.stat(name))
        hit = cls._by_name.get(name)
        if hit is not None and hit.identity == identity:
            return hit
        resolved = Path(name).resolve()
        hit = cls._cache.get(resolved)
        if hit is None or hit.identity != identity:
            hit = cls._cache[resolved] = cls(resolved)
        cls._by_name[name] = hit
        return hit

    @classmethod
    def forget(cls) -> None:
        """Drop every file (a forked child unpacks into a folder of its own)."""
        cls._cache.clear()
        cls._by_name.clear()


def _identity(st: os.stat_result) -> tuple:
    # the change time too: a file rewritten in place with its old modification time and size is another file
    return (st.st_dev, st.st_ino, st.st_mtime_ns, st.st_ctime_ns, st.st_size)


# a forked child unpacks into a folder of its own (scenarios.extraction): its parent's may go before it does
if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=FMUFile.forget)


def _holding_the_gil(function):
    """The same C function, called without releasing the GIL.

    FMPy loads FMUs with ``ctypes.CDLL``, whose calls release the GIL. A Python FMU (pythonfmu) takes it back
    at once, so every call is a GIL hand-off, and any other thread in the process can win it: a Dask
    worker's event loop made short runs 50 % slower. ``PYFUNCTYPE`` keeps the GIL; pythonfmu's
    ``PyGILState_Ensure`` is re-entrant, and a C FMU simply runs."""
    proto = ctypes.PYFUNCTYPE(function.restype, *function.argtypes)
    return proto(ctypes.cast(function, ctypes.c_void_p).value)


class Instance:
    """One FMU instance: FMPy's slave, its logger and the master's buffers for it.

    The calls the master makes are the same for both editions: :meth:`start`, :meth:`enter_initialization`,
    :meth:`set_real`, :meth:`exit_initialization`, :meth:`terminate`, :meth:`release`, and the raw
    ``c_set(component, vr, n, values)``, ``c_get(component, vr, n, values)`` and
    ``c_step(component, t, h, no_set_prior)`` from :meth:`bind`.
    """

    def __init__(self, name: str, file: FMUFile):
        self.name = name
        self.file = file
        self.fmi3 = file.fmi_version == 3
        self.messages: list[str] = []
        slave_class = FMU3Slave if self.fmi3 else FMU2Slave
        self.slave = slave_class(guid=file.md.guid, unzipDirectory=file.dir,
                                 modelIdentifier=file.md.coSimulation.modelIdentifier, instanceName=name)
        if not self.fmi3:
            self.callbacks = fmi2CallbackFunctions()
            self.callbacks.logger = fmi2CallbackLoggerTYPE(self._log2)
            self.callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(_libc.calloc)
            self.callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(_libc.free)
        self.instantiated = False
        self.failed = False
        self.key = InstancePool.key(file, name)
        self.k = 1          # steps every k-th plant step
        self.inputs: list[tuple[str, int | Callable[[float], float]]] = []
        self.outputs: list[str] = []

    # --- logging ----------------------------------------------------------------
    def _log2(self, env, instance_name, status, category, message):
        self._keep(status, message)

    def _log3(self, env, status, category, message):
        self._keep(status, message)

    def _keep(self, status: int, message: bytes | None) -> None:
        text = message.decode("utf-8", "replace") if message else ""
        label = STATUS_LABELS[status] if 0 <= status < len(STATUS_LABELS) else str(status)
        self.messages.append(f"[{label}] {text}")
        del self.messages[:-20]

    # --- life cycle -------------------------------------------------------------
    def start(self) -> None:
        """Instantiate, or reset an instance kept from an earlier run."""
        if self.instantiated:
            self.slave.reset()
        elif self.fmi3:
            self.slave.instantiate(loggingOn=True, logMessage=self._log3)
            self.instantiated = True
        else:
            self.slave.instantiate(callbacks=self.callbacks, loggingOn=True)
            self.instantiated = True
        self.messages.clear()

    def enter_initialization(self, t0: float) -> None:
        if self.fmi3:
            self.slave.enterInitializationMode(startTime=t0)
        else:
            self.slave.setupExperiment(startTime=t0)
            self.slave.enterInitializationMode()

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        (self.slave.setFloat64 if self.fmi3 else self.slave.setReal)(vrs, values)

    def exit_initialization(self) -> None:
        self.slave.exitInitializationMode()

    def terminate(self) -> None:
        self.slave.terminate()

    def release(self) -> None:
        """Free (the master has terminated it, unless it failed: then FMI allows only freeing it)."""
        if not self.instantiated:
            return
        try:
            self.slave.freeInstance()
        except Exception:
            pass
        self.instantiated = False

    # --- the step loop's calls --------------------------------------------------
    @property
    def function_names(self) -> tuple[str, str, str]:
        """(set, step, get): the FMI functions behind ``c_set``, ``c_step`` and ``c_get``, for error messages."""
        return (("fmi3SetFloat64", "fmi3DoStep", "fmi3GetFloat64") if self.fmi3 else
                ("fmi2SetReal", "fmi2DoStep", "fmi2GetReal"))

    def bind(self) -> None:
        """Bind ``c_set``, ``c_get`` and ``c_step``: FMPy's typed C functions, called directly (the master
        checks the status), with the FMI 2.0 argument lists for both editions.  Once per instance: a kept
        instance keeps its functions (the library and the component handle stay the same across resets)."""
        if self.__dict__.get("c_step") is not None:
            return
        f = self.slave._functions
        if not self.fmi3:
            self.c_set = _holding_the_gil(f["fmi2SetReal"])
            self.c_get = _holding_the_gil(f["fmi2GetReal"])
            self.c_step = _holding_the_gil(f["fmi2DoStep"])
            return
        raw_set, raw_get = _holding_the_gil(f["fmi3SetFloat64"]), _holding_the_gil(f["fmi3GetFloat64"])
        raw_step = _holding_the_gil(f["fmi3DoStep"])
        flags = [fmi3Boolean(), fmi3Boolean(), fmi3Boolean()]
        last = fmi3Float64()
        event, stop, early, last_ref = (ctypes.byref(x) for x in (*flags, last))
        self.c_set = lambda c, vr, n, values: raw_set(c, vr, n, values, n)
        self.c_get = lambda c, vr, n, values: raw_get(c, vr, n, values, n)
        self.c_step = lambda c, t, h, no_prior: raw_step(c, t, h, no_prior, event, stop, early, last_ref)

    def var(self, name: str, causalities: tuple[str, ...]):
        v = self.file.vars.get(name)
        if v is None or v.causality not in causalities:
            valid = sorted(n for n, x in self.file.vars.items() if x.causality in causalities)
            kind = "/".join(causalities)
            raise ScenarioError(f"{self.name} ({self.file.md.modelName}) has no {kind} {name!r}; "
                                f"valid: {', '.join(valid)}")
        return v


class InstancePool:
    """Instances kept between runs in one process, reset instead of freed and instantiated again.

    A run takes an instance of the same FMU file (path and modification time) and instance name if
    one is free, and gives it back, terminated, when it ends without error; the next run resets it
    (the state of a fresh instance, parameters set again).  ``limit`` instances are kept per key.
    ``enabled = False`` makes every run instantiate and free (the bench's baseline).
    """

    def __init__(self, limit: int = 4):
        self.limit = limit
        self.enabled = True
        self._free: dict[tuple, list[Instance]] = {}

    @staticmethod
    def key(file: FMUFile, name: str) -> tuple:
        """What a kept instance is matched on: the FMU file (path and :attr:`FMUFile.identity`) and instance
        name: an instance of a file since replaced is never handed out for the new one."""
        return (file.path, file.identity, name)

    def take(self, name: str, file: FMUFile) -> Instance:
        try:                                      # pop, not test-then-pop: threads may share the pool
            inst = self._free.get(self.key(file, name), []).pop() if self.enabled else None
        except IndexError:
            inst = None
        if inst is None:
            return Instance(name, file)
        inst.k, inst.failed = 1, False        # what the new run's plan sets again
        inst.messages.clear()
        return inst

    def give_back(self, inst: Instance) -> None:
        """Keep ``inst`` (instantiated, terminated) for the next run, or free it."""
        free = self._free.setdefault(inst.key, [])
        if self.enabled and not inst.failed and len(free) < self.limit:
            free.append(inst)
            return
        inst.release()

    def clear(self) -> None:
        """Free every kept instance."""
        for free in self._free.values():
            for inst in free:
                inst.release()
        self._free.clear()


#: the process's instance pool (sweep workers keep their instances between runs through it)
POOL = InstancePool()
