"""Monolithic references: the same physics core integrated as one ODE with ``solve_ivp``.

:func:`simulate_reference` builds the one-ODE model of any circuit (:class:`scenarios.one_ode.OneODE`): the
continuous forms of its FMUs (:mod:`components.continuous`, the physics objects of :mod:`components` with
the scenario's component parameters: paper defaults plus overrides, exactly as the FMUs get them) coupled by
the system's connections (no cut, no hold: a valve's flow is evaluated at the current chamber pressure), and
integrated with Radau at tight tolerances.  Digital controllers are sampled at their exact instants
``t_0 + k*T_s`` with the output held in between; input signals are evaluated continuously.  The run is split
at every sample instant and every event (load-profile switches, signal steps and ramp ends).

:func:`simulate_fixed_step` integrates the same right-hand side with classical RK4 at a fixed step (the
cheapest honest baseline for ``bench``).

:class:`ChoReference` and :class:`KimReference` are the papers' hand-coupled forms of the same equations
(valve + cylinder + load, servovalve + motor + load, written out for those two circuits): kept as the
independent check of the generic model (``tests/engine/one_ode_test.py``) and for the numerical
linearisation of the Cho system (``tests/papers/reproduce_cho_test.py``); they are no longer what
:func:`simulate_reference` runs.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from components.controllers import PID
from components.cylinder import DoubleActingCylinder
from components.gear_motor import GearMotor
from components.interfaces import FlowPort, RotationalLoadPort
from components.loads import RotationalLoad, TranslationalLoad
from components.pressure_valve import ProportionalPressureValve
from components.servovalve import Servovalve

from .catalogue import ResolvedScenario
from .model import ScenarioError
from .signals import make_signal
from .one_ode import OneODE, component_parameters  # noqa: F401  (component_parameters: public here)


@dataclass
class ReferenceResult:
    signals: np.ndarray
    nfev: int = 0
    #: time at which a ``limits`` bound was exceeded and the run stopped (rows after it are NaN), else None
    stopped_at: float | None = None


class _Base:
    """Shared driver: segments between samples/events, controller hold, recording."""

    command_input: str = ""     # "instance.input" driven by the controller or a signal

    def __init__(self, resolved: ResolvedScenario):
        self.resolved = resolved
        self.exp = resolved.experiment
        names = [c.name for c in resolved.system.components]
        self.controller = None
        self.measured = None
        if "controller" in names:
            comp = resolved.system.component("controller")
            if comp.fmu == "PIDController":
                self.controller = PID(component_parameters(resolved, "controller"))
            else:
                self.controller = self.make_controller(comp.fmu)
            src = [c.src for c in resolved.system.connections if c.dst.startswith("controller.")]
            self.controller_inputs = {c.dst.split(".", 1)[1]: c.src for c in resolved.system.connections
                                      if c.dst.startswith("controller.")}
            if not src:
                raise ScenarioError("controller has no connected measurement")
        self.signals = {k: make_signal(s) for k, s in self.exp.inputs.items()}
        self.u_held = 0.0

    def make_controller(self, fmu: str):
        raise ScenarioError(f"the {type(self).__name__} reference has no model of controller {fmu}")

    # subclasses: x0(), rhs(t, x, u), values(t, x, u) -> dict, events()
    def command(self, t: float) -> float:
        if self.controller is not None:
            return self.u_held
        fn = self.signals.get(self.command_input)
        return fn(t) if fn is not None else 0.0

    def sample_controller(self, t: float, x) -> None:
        vals = self.values(t, x, self.u_held)
        inputs = {}
        for name, src in self.controller_inputs.items():
            inputs[name] = vals[src]
        for target, fn in self.signals.items():
            if target.startswith("controller."):
                inputs[target.split(".", 1)[1]] = fn(t)
        self.u_held = self.controller.sample(inputs)

    def breakpoints(self) -> list[float]:
        t0, t1 = self.exp.start_time, self.exp.stop_time
        pts = {t0, t1}
        if self.controller is not None:
            ts = self.controller.clock.ts
            k = 0
            while t0 + k * ts < t1 - 1e-12:
                pts.add(t0 + k * ts)
                k += 1
        for te in self.events():
            if t0 < te < t1:
                pts.add(te)
        return sorted(pts)

    def events(self) -> list[float]:
        return []

    def _record_grid(self) -> np.ndarray:
        e = self.exp
        dt = e.output_interval or e.step_size
        n = int(math.ceil((e.stop_time - e.start_time) / dt - 1e-9))
        return np.minimum(e.start_time + dt * np.arange(n + 1), e.stop_time)

    def simulate(self, rtol: float = 1e-9, method: str = "Radau",
                 limits: dict[str, float] | None = None) -> ReferenceResult:
        """Integrate from start to stop time; record ``experiment.outputs`` on the output grid.

        ``limits`` (``{"instance.output": bound}``): stop once a recorded ``|signal|`` exceeds its bound,
        so a study of an unstable loop does not pay for integrating its blow-up.
        """
        grid = self._record_grid()
        pts = self.breakpoints()
        samples = set(self.breakpoints_samples())
        x = np.asarray(self.x0(), dtype=float)
        rec = {r: np.full(grid.size, np.nan) for r in self.exp.outputs}
        nfev = 0
        # held signals are recorded as the co-simulation does: at a sample instant the row shows the
        # value held *before* it (left limit), the new sample shows from the next row on; at the start
        # the first sample is the output already (FMI: outputs hold their t0 values after initialisation)
        first = pts[0] if pts[0] in samples else None
        if first is not None:
            self.sample_controller(first, x)
        vals = self.values(grid[0], x, self.u_held if self.controller is not None else self.command(grid[0]))
        for r in rec:
            rec[r][0] = vals[r]
        gi = 1
        for a, b in zip(pts[:-1], pts[1:]):
            if a in samples and a != first:
                self.sample_controller(a, x)
            u_seg = self.u_held
            mask = (grid > a + 1e-12) & (grid <= b + 1e-12)
            t_rec = np.clip(grid[mask], a, b)
            t_eval = np.append(t_rec, b) if (t_rec.size == 0 or t_rec[-1] < b) else t_rec

            def f(t, y):
                return self.rhs(t, y, self.command(t) if self.controller is None else u_seg)

            sol = solve_ivp(f, (a, b), x, method=method, rtol=rtol, atol=self.atol(), t_eval=t_eval)
            if not sol.success:
                raise RuntimeError(f"reference integration failed at t = {a}: {sol.message}")
            nfev += sol.nfev
            for j in range(t_rec.size):
                t = sol.t[j]
                vals = self.values(t, sol.y[:, j], self.command(t) if self.controller is None else u_seg)
                for r in rec:
                    rec[r][gi + j] = vals[r]
            gi += t_rec.size
            x = sol.y[:, -1]
            if limits and any(np.nanmax(np.abs(rec[k][:gi])) > bound for k, bound in limits.items()):
                return ReferenceResult(self._table(grid, rec), nfev, stopped_at=float(b))
        return ReferenceResult(self._table(grid, rec), nfev)

    def _table(self, grid: np.ndarray, rec: dict) -> np.ndarray:
        out = np.zeros(grid.size, dtype=[("time", "f8")] + [(r, "f8") for r in rec])
        out["time"] = grid
        for r, v in rec.items():
            out[r] = v
        return out

    def breakpoints_samples(self) -> list[float]:
        if self.controller is None:
            return []
        t0, t1, ts = self.exp.start_time, self.exp.stop_time, self.controller.clock.ts
        return [t0 + k * ts for k in range(int(math.ceil((t1 - t0) / ts - 1e-9)))]


class ChoReference(_Base):
    """Valve + cylinder + translational load (+ PID): state ``(x_s, v_s, p_A, p_B, y, v)``."""

    command_input = "valve.v_i"

    def __init__(self, resolved: ResolvedScenario):
        super().__init__(resolved)
        self.valve = ProportionalPressureValve(component_parameters(resolved, "valve"))
        self.cyl = DoubleActingCylinder(component_parameters(resolved, "cylinder"))
        self.load = TranslationalLoad(component_parameters(resolved, "load"))

    def x0(self):
        return [0.0, 0.0, *self.cyl.initial_state()]

    def external_force(self, t: float) -> float:
        """``load.F_ext`` from its signal (0 if the experiment does not drive it) [N]."""
        fn = self.signals.get("load.F_ext")
        return fn(t) if fn is not None else 0.0

    def events(self):
        """Switching instants of the external force (a step's time, a ramp's start and stop)."""
        sig = self.exp.inputs.get("load.F_ext")
        if sig is None:
            return []
        keys = {"step": ("time",), "ramp": ("start", "stop")}.get(sig.kind, ())
        return [float(sig.args[k]) for k in keys if k in sig.args]

    def atol(self):
        return np.array([1e-12, 1e-9, 1.0, 1.0, 1e-12, 1e-9])

    def rhs(self, t, x, v_i):
        x_s, v_s, pla, plb, y, v = x                       # liquid pressures (components.cylinder)
        pa, pb = self.cyl.pressures((pla, plb, y, v))
        fl = self.valve.flows(x_s, pa, pb)
        dxs, dvs = self.valve.spool_rhs((x_s, v_s), v_i, pa, pb)
        port = self.load.port(y, v, self.external_force(t))
        f, _ = self.cyl.rhs((pla, plb, y, v), 0.0, FlowPort(fl.q_a, 0.0, pa), FlowPort(fl.q_b, 0.0, pb), port)
        return [dxs, dvs, f[0], f[1], f[2], f[3]]

    def values(self, t, x, v_i):
        x_s, v_s, pla, plb, y, v = x
        pa, pb = self.cyl.pressures((pla, plb, y, v))
        cav_a, cav_b = self.cyl.cavity_volumes((pla, plb, y, v))
        out = {"valve.x_s": x_s, "valve.v_s": v_s, "valve.v_i": v_i, "cylinder.p_A": pa, "cylinder.p_B": pb,
               "cylinder.p_L": pa - pb, "cylinder.y": y, "cylinder.v": v, "cylinder.V_cav_A": cav_a,
               "cylinder.V_cav_B": cav_b,
               "cylinder.F": self.cyl.actuator_force((pla, plb, y, v)), "load.F_load": self.load.force(y, v, self.external_force(t)),
               "controller.u": v_i}
        fn = self.signals.get("controller.r")
        if fn is not None:
            out["controller.r"] = fn(t)
        return out


class KimReference(_Base):
    """Servovalve + two-chamber gear motor + rotational load (+ controller): state
    ``(x_v, omega, p_A, p_B, theta)``; the valve's port flows evaluated at the current chamber pressures."""

    command_input = "servovalve.u"

    def __init__(self, resolved: ResolvedScenario):
        super().__init__(resolved)
        self.valve = Servovalve(component_parameters(resolved, "servovalve"))
        self.motor = GearMotor(component_parameters(resolved, "motor"))
        self.load = RotationalLoad(component_parameters(resolved, "load"))

    def make_controller(self, fmu: str):
        from components.kim_controller import StateFeedback
        return StateFeedback(component_parameters(self.resolved, "controller"))

    def x0(self):
        return [self.valve.params.initial_spool, *self.motor.initial_state()]

    def atol(self):
        return np.array([1e-10, 1e-7, 1e-1, 1e-1, 1e-7])

    def events(self):
        p = self.load.params
        return [p.step_on, p.step_off]

    def _derivatives(self, t, x, u):
        """``d(omega, p_A, p_B, theta)/dt``: the ports' orifice form at ``tau = 0`` is the valve's flow at the
        current chamber pressures exactly."""
        x_v, w, pa, pb, th = x
        qa, qb = self.valve.ports(x_v, u, pa, pb)
        load = self.load.port(t, w)
        return self.motor.rhs((w, pa, pb, th), 0.0, qa, qb, RotationalLoadPort(load.torque, 0.0, load.inertia, w))

    def rhs(self, t, x, u):
        return [self.valve.spool_rate(x[0], u), *self._derivatives(t, x, u)]

    def values(self, t, x, u):
        x_v, w, pa, pb, th = x
        d, f = self._derivatives(t, x, u), self.valve.flows(x_v, pa, pb)
        out = {"servovalve.x_v": x_v, "servovalve.u": u, "servovalve.Q_A": f.q_a, "servovalve.Q_B": f.q_b,
               "servovalve.Q_L": 0.5 * (f.q_a - f.q_b), "motor.omega": w, "motor.p_A": pa, "motor.p_B": pb,
               "motor.p_L": pa - pb, "motor.theta": th, "motor.torque": self.motor.dm * (pa - pb),
               "motor.dpA_dt": d[1], "motor.dpB_dt": d[2], "load.T_L": self.load.torque(t, w), "controller.u": u}
        fn = self.signals.get("controller.r")
        if fn is not None:
            out["controller.r"] = fn(t)
        return out


#: the papers' hand-coupled references, by the experiment files' ``reference`` key
REFERENCES = {"cho": ChoReference, "kim": KimReference}


def hand_coupled_model(resolved: ResolvedScenario) -> _Base:
    """The paper's hand-coupled reference of a scenario (``reference = "cho"`` or ``"kim"``)."""
    name = resolved.scenario.reference
    if name not in REFERENCES:
        raise ScenarioError(f"scenario {resolved.scenario.name} has no hand-coupled reference (reference={name!r})")
    return REFERENCES[name](resolved)


def reference_model(resolved: ResolvedScenario) -> OneODE:
    """The one-ODE model of a resolved scenario (any circuit of the project's FMUs)."""
    return OneODE(resolved)


def simulate_reference(resolved: ResolvedScenario, rtol: float = 1e-9,
                       limits: dict[str, float] | None = None) -> ReferenceResult:
    """Monolithic Radau solution of a resolved scenario (``limits``: see :meth:`_Base.simulate`)."""
    return reference_model(resolved).simulate(rtol=rtol, limits=limits)


def simulate_fixed_step(resolved: ResolvedScenario, h: float) -> np.ndarray:
    """The same monolithic ODE with classical RK4 at fixed step ``h`` (benchmark baseline).

    Returns the final state; records nothing (the baseline is timed, not compared).
    """
    return reference_model(resolved).simulate_fixed_step(h)


def hand_coupled_fixed_step(resolved: ResolvedScenario, h: float) -> np.ndarray:
    """The paper's hand-coupled form (:func:`hand_coupled_model`) by classical RK4 at fixed step ``h``: the
    cheaper of the two monolithic baselines ``bench`` times (the generic one-ODE right-hand side costs some
    1.2 times as much per call).  Returns the final state."""
    from components.integrators import rk4_step

    model = hand_coupled_model(resolved)
    pts = model.breakpoints()
    samples = set(model.breakpoints_samples())
    x = [float(v) for v in model.x0()]
    for a, b in zip(pts[:-1], pts[1:]):
        if a in samples:
            model.sample_controller(a, x)
        n = max(1, int(math.ceil((b - a) / h - 1e-9)))
        dt = (b - a) / n
        for i in range(n):
            t = a + i * dt
            u = model.command(t)
            x = rk4_step(lambda y, tt: model.rhs(tt, y, u), x, t, dt)
    return np.asarray(x)
