"""Numerical integration used inside the FMUs and by the reference solutions.

* :func:`exponential_euler_step` -- exponential Rosenbrock-Euler: exact for
  linear systems, second order for nonlinear ones, A-stable; used for the stiff
  cylinder chambers (hydraulic mode ~1.45e4 rad/s) at communication steps far
  beyond the explicit stability limit.
* :func:`rk4_step` -- classical Runge-Kutta on plain floats; the Kim & Chang
  plant is benign (~350 rad/s) and the paper itself integrates it by RK4 at
  0.1 ms.
"""
from __future__ import annotations

import ctypes
import math
import os
import sys
from typing import Callable, Sequence

import numpy as np
from scipy.linalg import expm


def _openblas_thread_setters() -> list:
    """``openblas_set_num_threads_local`` of every OpenBLAS loaded in this process (numpy's and scipy's
    bundled copies; OpenBLAS 0.3.27 and later), found among the mapped libraries (Linux); [] elsewhere."""
    if not sys.platform.startswith("linux"):
        return []
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({line.split(None, 5)[5].strip() for line in fh
                            if len(line.split(None, 5)) == 6 and "openblas" in line.rsplit("/", 1)[-1]})
    except OSError:
        return []
    setters = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path, mode=os.RTLD_NOLOAD | os.RTLD_LOCAL)
            fn = lib.openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.argtypes, fn.restype = [ctypes.c_int], ctypes.c_int
        setters.append(fn)
    return setters


_BLAS_SETTERS = _openblas_thread_setters()


def serial_blas_begin() -> list[int]:
    """OpenBLAS single-threaded in the calling thread from now (the setting is per thread: the host's other
    threads are untouched); returns what :func:`serial_blas_end` restores.

    The cylinder's exponential of a 6x6 matrix goes through LAPACK; OpenBLAS hands even that to its thread
    pool, and on a loaded 2-core machine a 20 us exponential then takes 1-10 ms (docs/performance.md).  The
    result is the same: a 6x6 problem is computed alike on one thread."""
    return [fn(1) for fn in _BLAS_SETTERS]


def serial_blas_end(before: list[int]) -> None:
    """Give the calling thread back the OpenBLAS threads it had before :func:`serial_blas_begin`."""
    for fn, n in zip(_BLAS_SETTERS, before):
        fn(n)


try:   # scipy's own Pade kernels behind scipy.linalg.expm (private: without them, expm_kept is expm)
    from scipy.linalg import bandwidth
    from scipy.linalg._matfuncs_expm import pade_UV_calc, pick_pade_structure
except ImportError:       # pragma: no cover - another scipy layout
    pick_pade_structure = None


def expm_kept(a: np.ndarray, work: np.ndarray) -> np.ndarray:
    """``scipy.linalg.expm(a)`` of a square float64 matrix, the same steps of the same kernels, without its
    argument handling (a third of its time on a 6x6): ``work`` is its scratch, ``np.empty((5, n, n))``, kept
    by the caller.  A triangular or diagonal ``a`` (which expm treats apart), a scipy without these kernels or
    one they fail in: expm itself.  The result may be a view of ``work``: use it before the next call."""
    if pick_pade_structure is None:
        return expm(a)
    lower, upper = bandwidth(a)
    if lower == 0 or upper == 0:
        return expm(a)
    work[0] = a
    m, s = pick_pade_structure(work)
    if m < 0 or pade_UV_calc(work, m) != 0:
        return expm(a)
    e = work[0]
    for _ in range(s):
        e = e @ e
    return e


def exponential_euler_step(f: np.ndarray, jac: np.ndarray, x: np.ndarray, h: float) -> np.ndarray:
    """One exponential Rosenbrock-Euler step ``x + h*phi1(h*J)*f(x)``.

    ``phi1`` is evaluated through the exponential of the augmented matrix
    ``[[J, f], [0, 0]] * h`` whose upper-right column is ``h*phi1(h*J)*f``.
    """
    n = x.shape[0]
    m = np.zeros((n + 1, n + 1))
    m[:n, :n] = jac * h
    m[:n, n] = f * h
    e = expm(m)
    return x + e[:n, n]


def rk4_step(rhs: Callable[[Sequence[float], float], Sequence[float]], x: Sequence[float], tau: float,
             h: float) -> list[float]:
    """Classical 4th-order Runge-Kutta step of ``x' = rhs(x, tau)`` on plain floats."""
    k1 = rhs(x, tau)
    k2 = rhs([xi + 0.5 * h * ki for xi, ki in zip(x, k1)], tau + 0.5 * h)
    k3 = rhs([xi + 0.5 * h * ki for xi, ki in zip(x, k2)], tau + 0.5 * h)
    k4 = rhs([xi + h * ki for xi, ki in zip(x, k3)], tau + h)
    return [xi + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]


#: most internal sub-steps one communication step may take: the papers' runs need at most a few dozen
#: (motor: about 4 per 0.1 ms step; cylinder: 1 to 50), so this bounds the wall time of one doStep (well
#: under a second) when an absurd parameter or input makes the stiffness estimate explode
MAX_SUBSTEPS = 20_000


class SubstepLimitError(ArithmeticError):
    """A communication step would need more than :data:`MAX_SUBSTEPS` internal sub-steps."""


def substeps(h: float, h_max: float, what: str = "") -> tuple[int, float]:
    """Number and size of equal sub-steps of at most ``h_max`` covering ``h``.

    Raises :class:`SubstepLimitError` (naming ``what`` limits the sub-step) beyond :data:`MAX_SUBSTEPS`.
    """
    ratio = h / h_max if h_max > 0.0 else math.inf
    if not ratio <= MAX_SUBSTEPS:
        raise SubstepLimitError(f"a {h:.3g} s step needs sub-steps of {h_max:.3g} s ({what or 'stability limit'}): "
                                f"more than {MAX_SUBSTEPS} per communication step")
    n = max(1, int(math.ceil(ratio - 1e-9)))
    return n, h / n
