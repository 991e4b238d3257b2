"""The master's macro steps in C: ``scenarios/native/step_loop.c``, compiled once per machine with the system C
compiler (as ``build_fmus.py`` compiles the FMUs' guard) into a cache folder and called through ctypes with
the GIL held.

:class:`CompiledSteps` holds one run's plan (the instances' raw FMI functions, value references and value
slots) and runs a stretch of macro steps per call; :mod:`scenarios.master` falls back to its Python loop
when no compiler is there or ``HYDROSERVO_MASTER_LOOP=python`` is set.  Both loops make the same calls in the
same order with the same arithmetic: the results are the same to the last bit.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

SOURCE = Path(__file__).parent / "native" / "step_loop.c"
CFLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror")
#: ``python`` forces the Python loop (the bench's comparison, and the tests that the two agree)
ENV = "HYDROSERVO_MASTER_LOOP"


class HsInstance(ctypes.Structure):
    _fields_ = [("component", ctypes.c_void_p), ("set", ctypes.c_void_p), ("get", ctypes.c_void_p),
                ("step", ctypes.c_void_p), ("fmi3", ctypes.c_int), ("k", ctypes.c_int), ("n_in", ctypes.c_int),
                ("n_out", ctypes.c_int), ("in_vr", ctypes.POINTER(ctypes.c_uint)),
                ("in_slot", ctypes.POINTER(ctypes.c_int)), ("in_val", ctypes.POINTER(ctypes.c_double)),
                ("out_vr", ctypes.POINTER(ctypes.c_uint)), ("out_slot", ctypes.POINTER(ctypes.c_int)),
                ("out_val", ctypes.POINTER(ctypes.c_double))]


class HsPlan(ctypes.Structure):
    _fields_ = [("n_groups", ctypes.c_int), ("group_start", ctypes.POINTER(ctypes.c_int)),
                ("inst", ctypes.POINTER(HsInstance)), ("n_sig", ctypes.c_int),
                ("sig_slot", ctypes.POINTER(ctypes.c_int)), ("n_rec", ctypes.c_int),
                ("rec_slot", ctypes.POINTER(ctypes.c_int))]


class HsFail(ctypes.Structure):
    _fields_ = [("step", ctypes.c_long), ("instance", ctypes.c_int), ("call", ctypes.c_int), ("status", ctypes.c_int)]


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "hydroservo"


_LIB: list = []      # [function or None], once per process


def _compile() -> ctypes.CDLL | None:
    if not sys.platform.startswith("linux"):
        return None
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return None
    digest = hashlib.sha256(SOURCE.read_bytes() + " ".join(CFLAGS).encode()).hexdigest()[:16]
    out = _cache_dir() / f"step_loop_{digest}.so"
    if not out.exists():
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
            os.close(fd)
            proc = subprocess.run([cc, *CFLAGS, "-o", tmp, str(SOURCE)], capture_output=True, text=True)
            if proc.returncode != 0:
                os.unlink(tmp)
                return None
            os.replace(tmp, out)            # atomic: a concurrent process sees the old name or the whole file
        except OSError:
            return None
    return ctypes.PyDLL(str(out))            # PyDLL: called with the GIL held (the FMUs take it re-entrantly)


def macro_steps_function():
    """``hs_macro_steps`` of the compiled loop, or None (no compiler, not Linux, or ``HYDROSERVO_MASTER_LOOP=python``)."""
    if os.environ.get(ENV, "") == "python":
        return None
    if not _LIB:
        lib = _compile()
        fn = None
        if lib is not None:
            fn = lib.hs_macro_steps
            fn.restype = ctypes.c_int
            fn.argtypes = [ctypes.POINTER(HsPlan), ctypes.c_long, ctypes.c_long, ctypes.c_void_p, ctypes.c_long,
                           ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.POINTER(ctypes.c_long),
                           ctypes.c_long, ctypes.POINTER(HsFail)]
        _LIB.append(fn)
    return _LIB[0]


def _ints(values, ctype=ctypes.c_int):
    return (ctype * max(1, len(values)))(*values)


class CompiledSteps:
    """One run's plan for the compiled loop: built after initialisation (the instances' component pointers
    are known then) from the master's groups, value slots and record."""

    def __init__(self, fn, master, vals: list[float], rec_slots: list[int], grid: list[float]):
        self.fn = fn
        self.order = [inst for group in master.groups for inst in group]
        self._keep = []
        insts = (HsInstance * len(self.order))()
        for x, inst in zip(insts, self.order):
            raw = inst.__dict__.get("_raw_functions")       # the library's: the same for a kept instance
            if raw is None:
                f = inst.slave._functions
                names = ("fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep") if inst.fmi3 else \
                        ("fmi2SetReal", "fmi2GetReal", "fmi2DoStep")
                raw = inst._raw_functions = tuple(ctypes.cast(f[n], ctypes.c_void_p).value for n in names)
            x.component = inst.slave.component
            x.set, x.get, x.step = raw
            # an instance due every k >= n_steps steps is due at n = 0 alone in both loops (its step ends at the
            # stop time): clamped, so that a step of 1e30 s does not overflow the C int into 0 (n % 0: SIGFPE)
            x.fmi3, x.k = int(inst.fmi3), min(inst.k, len(grid))
            in_slots = [d if d.__class__ is int else master.slot[f"{inst.name}.{n}"] for n, d in inst.inputs]
            x.n_in, x.n_out = len(in_slots), len(inst.outputs)
            ins, outs = _ints(in_slots), _ints(inst.out_slots)
            self._keep += [ins, outs]
            x.in_vr, x.in_val = inst.in_vr, inst.in_val
            x.out_vr, x.out_val = inst.out_vr, inst.out_val
            x.in_slot, x.out_slot = ins, outs
        starts, n = [0], 0
        for group in master.groups:
            n += len(group)
            starts.append(n)
        self.signal_fns = list(master.signal_fns.values())
        sig_slots = [master.slot[t] for t in master.signal_fns]
        arrays = [_ints(starts), _ints(sig_slots), _ints(rec_slots)]
        self._keep += arrays + [insts]
        self.plan = HsPlan(len(master.groups), arrays[0], insts, len(sig_slots), arrays[1], len(rec_slots), arrays[2])
        self.vals = (ctypes.c_double * max(1, len(vals)))(*vals)
        self.times = grid                   # the signals see the same Python floats as in the Python loop
        self.grid = np.asarray(grid, dtype=float)
        self.n_steps = len(grid) - 1
        self.row = ctypes.c_long(0)
        self.fail = HsFail()

    def run(self, n0: int, n1: int, data: np.ndarray, row: int, every: int) -> int:
        """Macro steps ``n0 .. n1-1``, their rows into ``data`` from ``row``; the next row.  A failed FMU
        call raises :class:`FailedCall` with the step, the instance and the call (0 set, 1 step, 2 get)."""
        fns, grid = self.signal_fns, self.times
        if fns:
            sig = np.array([[fn(grid[n]) for fn in fns] for n in range(n0, n1)], dtype=float)
        else:
            sig = np.zeros(1)
        self.row.value = row
        status = self.fn(ctypes.byref(self.plan), n0, n1, self.grid.ctypes.data, self.n_steps, self.vals,
                         sig.ctypes.data, data.ctypes.data, ctypes.byref(self.row), every, ctypes.byref(self.fail))
        if status:
            f = self.fail
            raise FailedCall(f.step, self.order[f.instance], f.call, f.status, self.row.value)
        return self.row.value


class FailedCall(Exception):
    """A call of the compiled loop returned a status above Warning."""

    def __init__(self, step: int, instance, call: int, status: int, row: int):
        super().__init__(step, instance.name, call, status)
        self.step, self.instance, self.call, self.status, self.row = step, instance, call, status, row
