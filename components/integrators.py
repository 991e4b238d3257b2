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

import math
from typing import Callable, Sequence

import numpy as np
from scipy.linalg import expm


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
