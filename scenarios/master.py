"""Co-simulation master for FMI 2.0 and 3.0 co-simulation FMUs (FMPy underneath, :mod:`scenarios.instances`).

Fixed communication step ``H`` for the plant, multi-rate for slower
components (an instance whose step is an integer multiple ``k*H`` is stepped
every ``k``-th plant step; otherwise it is stepped at ``H`` and its own sample
clock decides when it samples).  The execution order is a list of groups:
groups run one after the other (Gauss-Seidel: a group sees the outputs the
groups before it produced in the same macro step), the members of a group run
in parallel (Jacobi: they all see the outputs from before the group).

Coupling: with ``coupling = "interface_jacobian"`` (default) the slope, rate
and operating-point signals of the ports (:mod:`components.interfaces`) are
exchanged with the values, and the receiving FMU integrates with the
linearised supply; ``"zoh"`` drops the slopes and rates (plain zero-order-hold
exchange of values) for comparison.

Errors lose nothing: if an FMU call fails the run stops, the result keeps
every row up to the failure, and ``result.error`` names the time, the
instance, the FMI function and the FMU's log messages.
"""
from __future__ import annotations

import math
import operator
import signal
from collections import deque
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import fmi2Real, fmi2True, fmi2ValueReference

from components.registry import CATEGORIES, FMUS, coupling_categories, inputs_in, jacobian_inputs, rate_input

from .instances import POOL, FMUFile, Instance
from .model import Experiment, ScenarioError, SystemStructure
from .signals import make_signal, make_signal_rate
from .steploop import CompiledSteps, FailedCall, macro_steps_function

#: every input of the project's FMUs that carries interface information (slopes, rates, evaluation times,
#: orifice edges), from the port registry (:func:`components.registry.jacobian_inputs`, per FMU); dropped by
#: coupling="zoh"
JACOBIAN_INPUTS = frozenset().union(*(jacobian_inputs(n) for n in FMUS))
COUPLINGS = ("interface_jacobian", "zoh")
#: most communication steps one run may take (the papers' longest run, Kim & Chang's 2 s at 0.1 ms, takes
#: 20,000; this is 100 s at 10 us, some 10 minutes of wall time): refused before anything is allocated
MAX_STEPS = 10_000_000
#: most rows one run may record (each row holds every recorded signal; 2e6 rows of 10 signals = 160 MB)
MAX_ROWS = 2_000_000

@dataclass
class CosimResult:
    """Outcome of a co-simulation run.

    ``signals`` is a structured array with ``time`` first, then one column per
    recorded ``instance.variable`` (SI units, see ``units``).  If the run
    failed, ``error`` says where and why and ``signals`` holds every row up to
    the failure.
    """

    signals: np.ndarray
    units: dict[str, str]
    error: str | None = None
    failed_at: float | None = None
    failed_instance: str | None = None
    wall_time: float = 0.0
    steps: int = 0
    meta: dict = field(default_factory=dict)
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None and not self.interrupted

    @property
    def status(self) -> str:
        """``ok``, ``failed`` or ``interrupted`` (what a result file's meta says)."""
        return "interrupted" if self.interrupted else "failed" if self.error else "ok"

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    @property
    def time(self) -> np.ndarray:
        return self.signals["time"]


class RunInterrupted(KeyboardInterrupt):
    """Ctrl-C (or SIGTERM through a :class:`scenarios.files.StopFlag`) stopped a run; ``result`` holds every
    row up to then.  A KeyboardInterrupt, so a loop of runs stops as on any Ctrl-C."""

    def __init__(self, result: "CosimResult"):
        super().__init__(f"interrupted at t = {result.failed_at:.9g} s")
        self.result = result


class _Stopped(Exception):
    """The stop flag was seen between two macro steps."""


def expand_outputs(outputs: list[str], system: SystemStructure, descriptions: dict, driven: set[str] = frozenset()
                   ) -> list[str]:
    """``outputs`` with ``"all"`` replaced by every output of every instance and every input that a
    connection or a signal (``driven``) drives, in the system's order; duplicates dropped."""
    if "all" not in outputs:
        return list(dict.fromkeys(outputs))
    connected = {c.dst for c in system.connections} | set(driven)
    every = []
    for comp in system.components:
        for v in descriptions[comp.name].modelVariables:
            ref = f"{comp.name}.{v.name}"
            if v.causality == "output" or (v.causality == "input" and ref in connected):
                every.append(ref)
    return list(dict.fromkeys([o for o in outputs if o != "all"] + every))


def rate_companion(ref: str, fmu: str) -> str | None:
    """``instance.<rate input>`` if FMU ``fmu`` has a rate input for signal input ``ref`` (the registry's
    signal ports: ``valve.v_i`` -> ``valve.dvi_dt``), else ``None``: a signal on ``ref`` then drives it with
    the signal's rate."""
    inst, name = _split(ref)
    rate = rate_input(fmu, name) if fmu in FMUS else None
    return f"{inst}.{rate}" if rate else None


def _split(ref: str) -> tuple[str, str]:
    if "." not in ref:
        raise ScenarioError(f"{ref!r} is not of the form instance.variable")
    inst, var = ref.split(".", 1)
    return inst, var


def check_experiment(e: Experiment) -> None:
    """Refuse a run whose times are not finite or that would take or record more than the limits
    (:data:`MAX_STEPS`, :data:`MAX_ROWS`), before anything is allocated."""
    for key in ("stop_time", "step_size", "start_time"):
        value = getattr(e, key)
        if not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ScenarioError(f"{key} = {value!r} s is not a finite number")
    if not e.step_size > 0:
        raise ScenarioError(f"step_size = {e.step_size} s must be > 0 s")
    if not e.stop_time > e.start_time:
        raise ScenarioError(f"stop_time = {e.stop_time} s must be after start_time = {e.start_time} s")
    steps = (e.stop_time - e.start_time) / e.step_size
    if steps > MAX_STEPS:
        raise ScenarioError(f"(stop_time - start_time)/step_size = {steps:.3g} communication steps exceeds the limit "
                            f"of {MAX_STEPS:,} steps per run; use a larger step_size or a shorter run")
    interval = e.output_interval if e.output_interval else e.step_size
    if not (isinstance(interval, (int, float)) and math.isfinite(interval) and interval > 0):
        raise ScenarioError(f"output_interval = {e.output_interval!r} s must be > 0 s")
    rows = steps / max(1.0, round(interval / e.step_size))
    if rows > MAX_ROWS:
        raise ScenarioError(f"the run would record {rows:.3g} rows, more than the limit of {MAX_ROWS:,}; "
                            f"set a larger output_interval")
    for name, h in e.steps.items():
        if not (isinstance(h, (int, float)) and h > 0 and math.isfinite(h)):
            raise ScenarioError(f"communication step of {name} = {h!r} s must be > 0 s")


def check_plan(system: SystemStructure, e: Experiment) -> None:
    """Refuse an order that does not list every component once, or a per-instance step of a component the
    system does not have (before any FMU is loaded; the one-ODE run checks the same)."""
    names = [c.name for c in system.components]
    seen = [n for g in (e.order or [names]) for n in g]
    for n in list(seen) + list(e.steps):
        if n not in names:
            raise ScenarioError(f"unknown component {n!r}; valid: {', '.join(names)}")
    if sorted(seen) != sorted(names):
        missing = sorted(set(names) - set(seen))
        dup = sorted({n for n in seen if seen.count(n) > 1})
        raise ScenarioError(f"order must list every component once; missing: {missing}, repeated: {dup}")


class Master:
    """Loads the FMUs of a system, connects them and steps them.

    Parameters
    ----------
    system : SystemStructure
    experiment : Experiment
    fmu_dir : Path
        Folder holding ``<FMU name>.fmu``.
    coupling : str
        ``"interface_jacobian"`` (every port member), ``"zoh"`` (values and operating points only), or member
        categories joined with ``+`` (:func:`components.registry.coupling_categories`).
    """

    def __init__(self, system: SystemStructure, experiment: Experiment, fmu_dir: Path,
                 coupling: str = "interface_jacobian"):
        try:
            self.categories = coupling_categories(coupling)
        except ValueError as exc:
            raise ScenarioError(str(exc)) from None
        self.system, self.experiment, self.coupling = system, experiment, coupling
        self.fmu_dir = Path(fmu_dir)
        self._check_experiment()
        self.instances: dict[str, Instance] = {}
        for comp in system.components:
            path = self.fmu_dir / f"{comp.fmu}.fmu"
            if not path.exists():
                raise ScenarioError(f"missing FMU {path} for component {comp.name!r}; "
                                    f"build it with: python build_fmus.py")
            try:
                file = FMUFile.get(path)
            except Exception as exc:  # a corrupt or foreign file
                raise ScenarioError(f"invalid FMU {path}: {exc}") from None
            self.instances[comp.name] = POOL.take(comp.name, file)
        try:
            self._plan()
        except ScenarioError:
            for inst in self.instances.values():   # kept ones are terminated already: give them back
                if inst.instantiated:
                    POOL.give_back(inst)
            raise

    # --- set-up -------------------------------------------------------------------
    def _check_experiment(self) -> None:
        check_experiment(self.experiment)
        check_plan(self.system, self.experiment)

    def _instance(self, name: str) -> Instance:
        inst = self.instances.get(name)
        if inst is None:
            raise ScenarioError(f"unknown component {name!r}; valid: {', '.join(self.instances)}")
        return inst

    def _plan(self) -> None:
        e = self.experiment
        # value slots: every output of every instance, plus signal-driven inputs
        self.slot: dict[str, int] = {}
        for inst in self.instances.values():
            for name in inst.file.output_names:
                self.slot[f"{inst.name}.{name}"] = len(self.slot)
        drivers: dict[str, object] = {}
        fmu_of = {comp.name: comp.fmu for comp in self.system.components}
        # the port members a coupling leaves out (zoh: every slope, rate, time and orifice edge)
        left_out = set(CATEGORIES) - self.categories
        dropped = {name: (inputs_in(f, left_out) if f in FMUS else (JACOBIAN_INPUTS if left_out else frozenset()))
                   for name, f in fmu_of.items()}
        for c in self.system.connections:
            si, sv = _split(c.src)
            di, dv = _split(c.dst)
            self._instance(si).var(sv, ("output",))
            self._instance(di).var(dv, ("input",))
            if dv in dropped[di]:
                continue
            if c.dst in drivers:
                raise ScenarioError(f"input {c.dst} is driven twice")
            drivers[c.dst] = self.slot[c.src]
        self.signal_fns: dict[str, Callable[[float], float]] = {}
        for target, sig in e.inputs.items():
            ti, tv = _split(target)
            self._instance(ti).var(tv, ("input",))
            if target in drivers:
                raise ScenarioError(f"input {target} is connected and also driven by a signal")
            fn = make_signal(sig)
            self.signal_fns[target] = fn
            self.slot[target] = len(self.slot)
            drivers[target] = fn
        for target, sig in e.inputs.items():           # an input's rate companion follows its signal
            companion = rate_companion(target, fmu_of[_split(target)[0]])
            if companion and companion not in drivers and "rate" in self.categories:
                fn = make_signal_rate(sig)
                self.signal_fns[companion] = fn
                self.slot[companion] = len(self.slot)
                drivers[companion] = fn
        # read back only the outputs something uses: a connection, the record, or the recorded inputs' drivers
        self.record = expand_outputs(e.outputs, self.system, {n: i.file.md for n, i in self.instances.items()},
                                     set(self.signal_fns))
        needed = set(self.record) | set(e.headline)
        needed |= {c.src for c in self.system.connections if c.dst in drivers or c.dst in needed}
        for inst in self.instances.values():
            inst.inputs = [(k.split(".", 1)[1], d) for k, d in drivers.items() if k.startswith(inst.name + ".")]
            inst.outputs = [n for n in inst.file.output_names if f"{inst.name}.{n}" in needed]
            inst.in_vr = (fmi2ValueReference * len(inst.inputs))(*[inst.file.vars[n].valueReference
                                                                   for n, _ in inst.inputs])
            inst.in_val = (fmi2Real * len(inst.inputs))()
            inst.out_vr = (fmi2ValueReference * len(inst.outputs))(*[inst.file.vars[n].valueReference
                                                                    for n, _ in [(o, 0) for o in inst.outputs]])
            inst.out_val = (fmi2Real * len(inst.outputs))()
            inst.out_slots = [self.slot[f"{inst.name}.{o}"] for o in inst.outputs]
            inst.bind()
            # every input as a value slot (a signal's slot is refreshed at each step start): one C-level gather
            slots = [d if d.__class__ is int else self.slot[f"{inst.name}.{n}"] for n, d in inst.inputs]
            inst.n_in = len(slots)
            inst.gather = (operator.itemgetter(*slots) if len(slots) > 1 else
                           (lambda v, s=slots[0]: (v[s],)) if slots else None)
        # parameters
        for comp in self.system.components:
            inst = self.instances[comp.name]
            for pname in comp.parameters:
                inst.var(pname, ("parameter",))
        # order
        names = list(self.instances)
        order = e.order or [names]
        seen = [n for g in order for n in g]
        for n in seen:
            self._instance(n)
        if sorted(seen) != sorted(names):
            missing = sorted(set(names) - set(seen))
            dup = sorted({n for n in seen if seen.count(n) > 1})
            raise ScenarioError(f"order must list every component once; missing: {missing}, repeated: {dup}")
        self.groups = [[self.instances[n] for n in g] for g in order]
        # multi-rate
        h = e.step_size
        for name, hi in e.steps.items():
            inst = self._instance(name)
            k = hi / h
            inst.k = int(round(k)) if abs(k - round(k)) < 1e-6 * max(1.0, k) and round(k) >= 1 else 1
        self._group_plan = [(g, all(inst.k == 1 for inst in g)) for g in self.groups]
        # recording: outputs by their slot, a connected input by the output that drives it
        for ref in self.record:
            if ref not in self.slot:
                i, v = _split(ref)
                self._instance(i).var(v, ("output", "input"))
                if not any(c.dst == ref for c in self.system.connections):
                    raise ScenarioError(f"{ref} is an input that nothing drives; record its source instead")
        self.units = {}
        for ref in self.record:
            i, v = _split(ref)
            self.units[ref] = self.instances[i].file.vars[v].unit or ""

    def _record_slot(self, ref: str) -> int:
        if ref in self.slot:
            return self.slot[ref]
        src = next(c.src for c in self.system.connections if c.dst == ref)
        return self.slot[src]

    # --- run ------------------------------------------------------------------------
    def run(self, progress: Callable[[float], None] | None = None, stop=None) -> CosimResult:
        """Initialise, step to ``stop_time`` and give every instance back (kept for the next run).

        ``stop``: an object whose ``pressed`` is polled between macro steps (a :class:`scenarios.files.StopFlag`).
        Stopped by it, or by a KeyboardInterrupt -- also one that fired inside an FMU's own Python and came back
        as a failed FMU call -- the run raises :class:`RunInterrupted` with every row up to then."""
        own_stop = None
        if stop is None and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            # Ctrl-C as a flag for the length of the run: a KeyboardInterrupt raised inside an FMU's Python comes
            # back as a failed FMU call (or a failed instantiation) and would be reported as the FMU's error
            from .files import StopFlag

            own_stop = stop = StopFlag((signal.SIGINT,)).__enter__()
        try:
            return self._run(progress, stop)
        finally:
            if own_stop is not None:
                own_stop.__exit__(None, None, None)

    def _run(self, progress, stop) -> CosimResult:
        e = self.experiment
        t0, h = e.start_time, e.step_size
        grid = self._time_grid()
        n_steps = len(grid) - 1
        every = max(1, int(round(e.output_interval / h))) if e.output_interval else 1
        every = min(every, max(1, n_steps))     # rows at the end only either way; fits the C loop's long
        rec_slots = [self._record_slot(r) for r in self.record]
        data = np.full((n_steps // every + 2, 1 + len(rec_slots)), np.nan)
        vals = [0.0] * len(self.slot)
        self._where = ["initialisation", t0]
        wall0 = _time.perf_counter()
        error = None
        interrupted = False
        row = 0
        try:
            self._initialise(t0, vals)
            data[0, 0], data[0, 1:] = t0, [vals[s] for s in rec_slots]
            row = 1
            next_report = 0.0
            compiled = macro_steps_function()
            if compiled is not None:
                # the compiled loop, a stretch of steps per call (whole rows: a stop lands on a row's time)
                loop = CompiledSteps(compiled, self, vals, rec_slots, grid)
                # with a progress bar about a hundredth of the run per call; without, about 256 steps (the
                # stop flag is polled between calls: a few milliseconds): a short run is one or two calls
                stretch = every * max(1, (min(256, n_steps // 100) if progress is not None else 256) // every)
                n = 0
                while n < n_steps:
                    if stop is not None and stop.pressed:
                        self._where[1] = grid[n]
                        raise _Stopped
                    n1 = min(n_steps, n + stretch)
                    try:
                        row = loop.run(n, n1, data, row, every)
                    except FailedCall as fail:
                        row = fail.row
                        self._where[0], self._where[1] = fail.instance.name, grid[fail.step]
                        raise FMICallException(fail.instance.function_names[fail.call], fail.status) from None
                    n = n1
                    if progress is not None and n / n_steps >= next_report:
                        progress(n / n_steps)
                        while next_report <= n / n_steps:
                            next_report += 0.01
            for n in range(n_steps if compiled is None else 0):
                if stop is not None and stop.pressed:
                    self._where[1] = grid[n]       # stopped where step n would start: the last row's time
                    raise _Stopped
                self._macro_step(n, grid, vals)
                if (n + 1) % every == 0 or n + 1 == n_steps:
                    data[row, 0], data[row, 1:] = grid[n + 1], [vals[s] for s in rec_slots]
                    row += 1
                if progress is not None and (n + 1) / n_steps >= next_report:
                    progress((n + 1) / n_steps)
                    next_report += 0.01
        except FMICallException as exc:
            if self._interrupted_inside() or (stop is not None and stop.pressed):
                interrupted = True
                inst = self.instances.get(self._where[0])
                if inst is not None:
                    inst.failed = True              # its state is whatever the interrupt left: free it
            else:
                error = self._failure(exc)
        except (_Stopped, KeyboardInterrupt):
            interrupted = True
        finally:
            self._finish()
        names = ["time"] + self.record
        out = np.zeros(row, dtype=[(nm, "f8") for nm in names])
        for j, nm in enumerate(names):
            out[nm] = data[:row, j]
        failed_at = self._where[1] if error or interrupted else None
        result = CosimResult(out, {"time": "s", **self.units}, error, failed_at, self._where[0] if error else None,
                             _time.perf_counter() - wall0, n_steps,
                             meta=dict(coupling=self.coupling, step_size=h, stop_time=e.stop_time),
                             interrupted=interrupted)
        if interrupted:
            raise RunInterrupted(result)
        return result

    def _interrupted_inside(self) -> bool:
        """A KeyboardInterrupt that fired inside an FMU's Python: the FMU logs it and returns an error."""
        inst = self.instances.get(self._where[0])
        return inst is not None and any("KeyboardInterrupt" in m for m in inst.messages)

    def _time_grid(self) -> list[float]:
        e = self.experiment
        n_steps = int(math.ceil((e.stop_time - e.start_time) / e.step_size - 1e-9))
        # start + n*h for each n, as floats: numpy's products and sums are Python's, a third of the time
        return (e.start_time + np.arange(n_steps) * e.step_size).tolist() + [e.stop_time]

    def _initialise(self, t0: float, vals: list[float]) -> None:
        """Instantiate (or reset), set parameters and the inputs' start values, exit initialisation."""
        for inst in self.instances.values():
            self._where[0] = inst.name
            inst.start()
        for comp in self.system.components:
            inst = self.instances[comp.name]
            self._where[0] = inst.name
            inst.enter_initialization(t0)
            if comp.parameters:
                vrs = [inst.file.vars[p].valueReference for p in comp.parameters]
                inst.set_real(vrs, [float(x) for x in comp.parameters.values()])
            sig_inputs = [(n, d) for n, d in inst.inputs if callable(d)]
            if sig_inputs:
                inst.set_real([inst.file.vars[n].valueReference for n, _ in sig_inputs],
                              [d(t0) for _, d in sig_inputs])
        for target, fn in self.signal_fns.items():
            vals[self.slot[target]] = fn(t0)
        # leave initialisation against the execution order, each group with its connected inputs set
        # from the start-time outputs of the groups after it: the controller (first in the order)
        # then takes its provisional t0 sample from the plant's initial state, as at its first step
        ready: set[int] = set(self.slot[t] for t in self.signal_fns)
        for group in reversed(self.groups):
            for inst in group:
                self._where[0] = inst.name
                known = [(vr, vals[d]) for (name, d), vr in zip(inst.inputs, inst.in_vr)
                         if d.__class__ is int and d in ready]
                if known:
                    inst.set_real([vr for vr, _ in known], [v for _, v in known])
            for inst in group:
                self._where[0] = inst.name
                inst.exit_initialization()
                self._read(inst, vals)
            ready.update(slot for inst in group for slot in inst.out_slots)

    def _macro_step(self, n: int, grid: list[float], vals: list[float]) -> None:
        """Step every group from grid[n]: Gauss-Seidel between groups, Jacobi inside one."""
        t = grid[n]
        n_steps = len(grid) - 1
        self._where[1] = t
        for target, fn in self.signal_fns.items():
            vals[self.slot[target]] = fn(t)
        for group, every_step in self._group_plan:
            active = group if every_step else [inst for inst in group if n % inst.k == 0]
            for inst in active:
                if inst.n_in:
                    self._where[0] = inst.name
                    buf = inst.in_val
                    buf[:] = inst.gather(vals)
                    status = inst.c_set(inst.slave.component, inst.in_vr, inst.n_in, buf)
                    if status > 1:
                        raise FMICallException(inst.function_names[0], status)
            for inst in active:
                self._where[0] = inst.name
                hi = grid[n + inst.k if n + inst.k < n_steps else n_steps] - t
                status = inst.c_step(inst.slave.component, t, hi, fmi2True)
                if status > 1:
                    raise FMICallException(inst.function_names[1], status)
            for inst in active:
                self._where[0] = inst.name
                self._read(inst, vals)

    def _failure(self, exc: FMICallException) -> str:
        """Mark the failed instance and say where and why the run stopped."""
        current, t = self._where
        inst = self.instances.get(current)
        reason = ""
        if inst is not None:
            inst.failed = True
            errors = [m for m in inst.messages if m.startswith("[error]") and "Fatal py" not in m]
            reason = errors[0][len("[error] "):] if errors else "; ".join(inst.messages[-2:])
        return f"{current} failed at t = {t:.9g} s in {exc.function}" + (f": {reason}" if reason else "")

    def _read(self, inst: Instance, vals: list[float]) -> None:
        if inst.outputs:
            status = inst.c_get(inst.slave.component, inst.out_vr, len(inst.outputs), inst.out_val)
            if status > 1:
                raise FMICallException(inst.function_names[2], status)
            deque(map(vals.__setitem__, inst.out_slots, inst.out_val), 0)      # the copy loop in C

    def _finish(self) -> None:
        """Terminate the instances and give them back to the pool (a failed one is freed)."""
        for inst in self.instances.values():
            if inst.instantiated and not inst.failed:
                try:
                    inst.terminate()
                except Exception:
                    inst.failed = True
            if inst.instantiated:
                POOL.give_back(inst)
