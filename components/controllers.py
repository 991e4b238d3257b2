"""Digital controllers: the sampled-controller base and a PID -- Cho (2001), eqs. (3.6)-(3.7).

A sampled controller has a discrete state ``x_k``, reads its inputs at its own
sample instants ``t_k = k*T_s`` and holds its output in between (zero-order
hold)::

    u_k     = g(x_k, in_k)          output, held on [t_k, t_k+1)
    x_{k+1} = f(x_k, in_k)          state update

:class:`SampleClock` decides which instants fall in a communication step, so
the controller samples at ``k*T_s`` whatever the communication step is: when
the step is a divisor of ``T_s`` (the papers' 0.1 ms and 5 ms) every sample
sees its inputs at exactly ``t_k``; otherwise it uses the latest inputs the
master has set before ``t_k`` (documented in docs/design-of-the-cut.md and the README limits).
"""
from __future__ import annotations

import math

from .parameters import ParamSpec, ParameterError, ParameterSet, anyreal, nonnegative, paper_parameters, positive

#: relative tolerance when comparing a time with a sample instant
TIME_TOLERANCE = 1e-9
#: most samples one communication step may take (as integrators.MAX_SUBSTEPS for sub-steps): a sample time
#: far below the step (1e-300 s in a 1 ms step) would otherwise loop for ever inside the step
MAX_SAMPLES_PER_STEP = 20_000


class SampleLimitError(ArithmeticError):
    """A communication step would take more than :data:`MAX_SAMPLES_PER_STEP` samples."""


class SampleClock:
    """Sample instants ``t_k = t_0 + k*T_s`` counted by integer index (no drift)."""

    def __init__(self, sample_time: float, start_time: float = 0.0):
        if not sample_time > 0.0 or not math.isfinite(sample_time):
            raise ParameterError(f"sample_time = {sample_time!r} s is out of range: must be > 0 s")
        self.ts = sample_time
        self.t0 = start_time
        self.k = 0

    def next_instant(self) -> float:
        return self.t0 + self.k * self.ts

    def is_due(self, t_start: float, h: float) -> bool:
        """Whether :meth:`due` would take an instant in ``[t_start, t_start + h)`` (the clock not advanced)."""
        return self.next_instant() < t_start + h - TIME_TOLERANCE * max(1.0, abs(t_start) + h)

    def due(self, t_start: float, h: float) -> int:
        """Number of sample instants in ``[t_start, t_start + h)`` still to be taken (advances the clock).

        Raises :class:`SampleLimitError` (the clock unchanged) when that is more than
        :data:`MAX_SAMPLES_PER_STEP`."""
        tol = TIME_TOLERANCE * max(1.0, abs(t_start) + h)
        ahead = t_start + h - tol - self.next_instant()
        if ahead > MAX_SAMPLES_PER_STEP * self.ts:
            raise SampleLimitError(f"sample_time = {self.ts:.6g} s asks for about {ahead / self.ts:.3g} samples in "
                                   f"a {h:.6g} s communication step: more than {MAX_SAMPLES_PER_STEP} (raise "
                                   f"sample_time or shorten the step)")
        n = 0
        while self.next_instant() < t_start + h - tol:
            self.k += 1
            n += 1
        return n


class SampledController:
    """Base of the digital controllers: ``output``/``update`` at sample instants.

    Subclasses implement :meth:`output` (``g``), :meth:`update` (``f``) and
    keep their memory in the list ``self.state`` so that it can be saved and
    restored as one vector.
    """

    input_names: tuple[str, ...] = ()

    def __init__(self, sample_time: float):
        self.clock = SampleClock(sample_time)
        self.state: list[float] = []
        self.u = 0.0
        #: (state, u) from before the provisional first sample, until the first step retakes it
        self.before_first: tuple[list[float], float] | None = None

    def reset(self) -> None:  # pragma: no cover - overridden
        self.state = []

    def output(self, inputs: dict[str, float]) -> float:
        raise NotImplementedError

    def update(self, inputs: dict[str, float]) -> None:
        raise NotImplementedError

    def sample(self, inputs: dict[str, float]) -> float:
        """Take one sample: compute the held output from ``x_k``, then advance the state."""
        self.u = self.output(inputs)
        self.update(inputs)
        return self.u

    def initial_sample(self, t0: float, inputs: dict[str, float]) -> float:
        """Take the sample at ``t0`` during initialisation, from the inputs set then.

        FMI 2.0: after exitInitializationMode every output holds its start-time value, so a
        master that exchanges only after the first step (a Jacobi master, a container) still sees
        the first command.  The sample is provisional: the first step from ``t0`` takes it again
        with the inputs set for that step (FMI lets a master set inputs at ``t0`` after
        initialisation), so a master that sets them gets exactly a sample at ``t0``.
        """
        self.clock.t0, self.clock.k = t0, 0
        self.before_first = (list(self.state), self.u)
        self.sample(inputs)
        self.clock.k = 1
        return self.u

    def advance(self, t: float, h: float, inputs: dict[str, float]) -> float:
        """Take every sample due in ``[t, t+h)`` with ``inputs``; return the held output."""
        if self.before_first is not None:
            if abs(t - self.clock.t0) <= TIME_TOLERANCE * max(1.0, abs(t)):
                self.state, self.u = list(self.before_first[0]), self.before_first[1]
                self.clock.k = 0
            self.before_first = None
        for _ in range(self.clock.due(t, h)):
            self.sample(inputs)
        return self.u


PID_SPECS: tuple[ParamSpec, ...] = (
    positive("sample_time", "s", "sampling period T_s"),
    anyreal("kp", "V/unit", "proportional gain K_p (volts per unit of the measured quantity)"),
    anyreal("ki", "V/(unit.s)", "integral gain K_i = K_p/T_i"),
    anyreal("kd", "V.s/unit", "derivative gain K_d = K_p*T_d"),
    nonnegative("derivative_filter", "s", "time constant T_f of the derivative filter K_d s/(1 + T_f s)"),
    anyreal("u_min", "V", "lower output limit"),
    anyreal("u_max", "V", "upper output limit"),
    positive("tracking_time", "s", "anti-windup back-calculation time constant T_t"),
    anyreal("u_offset", "V", "output bias added to the PID action"),
)


def pid_defaults(**overrides: float) -> ParameterSet:
    """Cho (2001) force-loop PID settings from ``params/cho2001.toml``."""
    return paper_parameters("cho2001", "pid", PID_SPECS, **overrides)


class PID(SampledController):
    """Discrete PID, eq. (3.6) ``G_c = K_p + K_i/s + K_d s`` with filter and anti-windup.

    * integral: forward Euler, ``I_{k+1} = I_k + K_i T_s e_k + (T_s/T_t)(u_k - v_k)``
      (back-calculation: ``v_k`` unsaturated, ``u_k`` saturated output);
    * derivative: ``K_d s/(1 + T_f s)`` by backward Euler,
      ``D_k = (T_f D_{k-1} + K_d (e_k - e_{k-1}))/(T_f + T_s)``; the first sample
      has no previous error and takes ``D_0 = 0``;
    * ``u_k = sat(K_p e_k + I_k + D_k + u_offset)``.

    Inputs: reference ``r`` and measurement ``y`` (same unit); error ``e = r - y``.
    State: ``[I, D, e_prev, has_prev]``.
    """

    input_names = ("r", "y")

    def __init__(self, params: ParameterSet):
        if params.u_max < params.u_min:
            raise ParameterError(f"pid.u_max = {params.u_max:g} V is below u_min = {params.u_min:g} V")
        super().__init__(params.sample_time)
        self.params = params
        self.reset()

    def reset(self) -> None:
        self.state = [0.0, 0.0, 0.0, 0.0]
        self.u = self._saturate(self.params.u_offset)

    def _saturate(self, v: float) -> float:
        return min(max(v, self.params.u_min), self.params.u_max)

    def _terms(self, e: float) -> tuple[float, float]:
        p = self.params
        integral, deriv, e_prev, has_prev = self.state
        if has_prev:
            deriv = (p.derivative_filter * deriv + p.kd * (e - e_prev)) / (p.derivative_filter + p.sample_time)
        else:
            deriv = 0.0
        v = p.kp * e + integral + deriv + p.u_offset
        return v, deriv

    def output(self, inputs: dict[str, float]) -> float:
        v, _ = self._terms(inputs["r"] - inputs["y"])
        return self._saturate(v)

    def update(self, inputs: dict[str, float]) -> None:
        p = self.params
        e = inputs["r"] - inputs["y"]
        v, deriv = self._terms(e)
        u = self._saturate(v)
        integral = self.state[0] + p.ki * p.sample_time * e + p.sample_time / p.tracking_time * (u - v)
        self.state = [integral, deriv, e, 1.0]
