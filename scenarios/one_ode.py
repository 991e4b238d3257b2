"""One ODE for any circuit: the continuous forms of its FMUs coupled through its connections, no cut.

:class:`OneODE` builds, for a resolved scenario, the continuous form (:mod:`components.continuous`) of every
component from the component's parameters (the FMU's paper defaults plus the scenario's overrides, as the
FMU gets them) and wires them by the system's variable-level connections and the experiment's signals:

* every output of every instance is a slot of one value list; a connected input reads its source's slot,
  a signal-driven input (and its rate companion, as the master drives it) a slot refreshed from the signal
  at each instant, any other input its FMU start value;
* the output groups are evaluated in an order in which each group's direct-feedthrough inputs are known
  (a valve's flows after the actuator's pressures, which come from the state; a load after the motion),
  found by a topological sort of the groups -- an algebraic loop is refused, naming its variables;
* the states of all instances form one vector, integrated with Radau at tight tolerances.  The run is
  split at every sample instant of every sampled controller and at every event (load-profile switches,
  signal steps and ramp ends); a controller samples its inputs at ``t_0 + k T_s`` and holds its outputs,
  recorded as the co-simulation records them (left limit at a sample instant, the first sample at the
  start).  Controllers due at one instant sample the same values (none sees another's new output).

Nothing here knows an FMU or a pair of FMUs: the wiring is compiled once into index lists and closures, so
the right-hand side builds no dict.  ``ChoReference`` and ``KimReference`` in :mod:`scenarios.reference` are
the papers' hand-coupled forms; ``tests/engine/one_ode_test.py`` shows this model equals them.
"""
from __future__ import annotations

import importlib
import math
from types import SimpleNamespace

import numpy as np
from scipy.integrate import solve_ivp

from components.continuous import FORMS, signal_events
from components.integrators import rk4_step
from components.parameters import ParameterSet

from .catalogue import ResolvedScenario
from .model import ScenarioError
from .signals import make_signal, make_signal_rate


def adapter_class(fmu: str):
    """The adapter class of FMU ``fmu`` (its variables, units and start values)."""
    module = importlib.import_module(f"components.adapters.{fmu}")
    return getattr(module, fmu)


def component_parameters(resolved: ResolvedScenario, instance: str) -> ParameterSet:
    """Paper defaults of an instance's FMU with the scenario's overrides applied."""
    comp = resolved.system.component(instance)
    cls = adapter_class(comp.fmu)
    values = cls.default_values()
    values.update(comp.parameters)
    return ParameterSet(cls.PARAMETERS, values, owner=instance)


def _split(ref: str) -> tuple[str, str]:
    if ref.count(".") < 1:
        raise ScenarioError(f"{ref!r} is not of the form instance.variable")
    return tuple(ref.split(".", 1))  # type: ignore[return-value]


def _generate(name: str, signals, nodes, derivs=None):
    """A function ``name(t, x, v)`` as straight-line code: the signals into their slots, then each output
    group called with its inputs gathered from ``v`` and its needed outputs stored back (outputs that are
    states copied from ``x``), then (``derivs``) the derivatives concatenated.  ``nodes``:
    ``(fn, in_slots, s, e, [(position, slot)], states)``; ``derivs``:
    ``(fn, in_slots, s, e)``.  Generated once per model, so the right-hand side is a plain sequence of
    calls: no loop over the wiring, no dict."""
    env: dict = {}
    lines = [f"def {name}(t, x, v):"]

    def args(slots):
        return "(" + "".join(f"v[{j}], " for j in slots) + ")"

    for i, (j, fn) in enumerate(signals):
        env[f"sig{i}"] = fn
        lines.append(f"    v[{j}] = sig{i}(t)")
    for i, (fn, in_slots, s, e, pairs, states) in enumerate(nodes):
        if fn is None:                      # outputs that are states
            lines += [f"    v[{j}] = x[{s + states[k]}]" for k, j in pairs]
            continue
        env[f"grp{i}"] = fn
        lines.append(f"    o = grp{i}(t, x[{s}:{e}], {args(in_slots)})")
        lines += [f"    v[{j}] = o[{k}]" for k, j in pairs]
    if derivs is not None:
        for i, (fn, in_slots, s, e) in enumerate(derivs):
            env[f"der{i}"] = fn
            lines.append(f"    d{i} = der{i}(t, x[{s}:{e}], {args(in_slots)})")
        lines.append("    return [" + "".join(f"*d{i}, " for i in range(len(derivs))) + "]")
    else:
        lines.append("    return v")
    source = "\n".join(lines)
    exec(compile(source, f"<one_ode {name}>", "exec"), env)
    fn = env[name]
    fn.source = source
    return fn


class OneODE:
    """A resolved scenario as one ODE (see the module docstring)."""

    def __init__(self, resolved: ResolvedScenario):
        from .master import check_experiment, check_plan, expand_outputs, rate_companion

        self.resolved = resolved
        self.exp = e = resolved.experiment
        system = resolved.system
        check_experiment(e)          # the co-simulation's checks, though the one ODE has no steps or order
        check_plan(system, e)
        self.forms, self.adapters = {}, {}
        for comp in system.components:
            if comp.fmu not in FORMS:
                raise ScenarioError(f"component {comp.name}: FMU {comp.fmu!r} has no continuous form; valid: "
                                    f"{', '.join(FORMS)}")
            self.adapters[comp.name] = adapter_class(comp.fmu)
            self.forms[comp.name] = FORMS[comp.fmu](component_parameters(resolved, comp.name))
        inputs = {n: {v.name: v for v in a.INPUTS} for n, a in self.adapters.items()}
        outputs = {n: {v.name: v for v in a.OUTPUTS} for n, a in self.adapters.items()}

        def check(ref: str, kind: str) -> tuple[str, str]:
            inst, var = _split(ref)
            if inst not in self.forms:
                raise ScenarioError(f"unknown component {inst!r} in {ref!r}; valid: {', '.join(self.forms)}")
            table = inputs[inst] if kind == "input" else outputs[inst]
            if var not in table:
                raise ScenarioError(f"{ref}: {self.adapters[inst].__name__} has no {kind} {var!r}; valid: "
                                    f"{', '.join(table)}")
            return inst, var

        # value slots: every output, then the inputs that are not connected
        self.slot: dict[str, int] = {}
        self.vals: list[float] = []
        for inst, table in outputs.items():
            for name, var in table.items():
                self.slot[f"{inst}.{name}"] = len(self.vals)
                self.vals.append(float(var.start))
        source: dict[str, str] = {}
        for c in system.connections:
            check(c.src, "output")
            check(c.dst, "input")
            if c.dst in source:
                raise ScenarioError(f"input {c.dst} is driven twice")
            source[c.dst] = c.src
        self.signals: list[tuple[int, object]] = []
        driven: dict[str, object] = {}
        for target, sig in e.inputs.items():
            check(target, "input")
            if target in source:
                raise ScenarioError(f"input {target} is connected and also driven by a signal")
            driven[target] = make_signal(sig)
        for target, sig in e.inputs.items():           # an input's rate companion follows its signal (master)
            companion = rate_companion(target, self.forms[_split(target)[0]].FMU)
            if companion and companion not in driven and companion not in source:
                driven[companion] = make_signal_rate(sig)
        for inst, table in inputs.items():
            for name, var in table.items():
                ref = f"{inst}.{name}"
                if ref not in source:
                    self.slot[ref] = len(self.vals)
                    self.vals.append(float(var.start))
        for ref, src in source.items():
            self.slot[ref] = self.slot[src]
        for ref, fn in driven.items():
            self.signals.append((self.slot[ref], fn))
        self._source, self._driven = source, driven

        # states
        self.state_slices: dict[str, tuple[int, int]] = {}
        x0, atol = [], []
        for inst, form in self.forms.items():
            s = len(x0)
            x0 += [float(v) for v in form.x0()]
            atol += list(form.ATOL)
            if len(x0) - s != len(form.STATES) or len(atol) != len(x0):
                raise ScenarioError(f"{inst}: continuous form of {form.FMU} has {len(x0) - s} initial states "
                                    f"for {len(form.STATES)} names")
            self.state_slices[inst] = (s, len(x0))
        self._x0, self._atol = x0, np.array(atol, dtype=float)

        # output groups, in evaluation order
        groups = []        # (inst, Group, in_slots, out_slots)
        producer: dict[int, int] = {}
        for inst, form in self.forms.items():
            for g in form.groups():
                for name in g.outputs:
                    check(f"{inst}.{name}", "output")
                in_slots = [self.slot[f"{inst}.{check(f'{inst}.{n}', 'input')[1]}"] for n in g.inputs]
                out_slots = [self.slot[f"{inst}.{n}"] for n in g.outputs]
                for j in out_slots:
                    producer[j] = len(groups)
                groups.append((inst, g, in_slots, out_slots))
        missing = [f"{inst}.{n}" for inst in self.forms for n in outputs[inst]
                   if self.slot[f"{inst}.{n}"] not in producer]
        if missing:
            raise ScenarioError(f"the continuous forms compute no value for {', '.join(missing)}")
        order = self._order(groups, producer)

        # derivatives and the groups the right-hand side needs (only the outputs some derivative reads)
        self.derivs = []
        need: set[int] = set()
        for inst, form in self.forms.items():
            s, e_ = self.state_slices[inst]
            if e_ > s:
                idx = [self.slot[f"{inst}.{check(f'{inst}.{n}', 'input')[1]}"] for n in form.DERIVATIVE_INPUTS]
                self.derivs.append((form.derivatives, idx, s, e_))
                need.update(idx)
        self._groups, self._order_list = groups, order
        for kind in ("constant", "held"):
            chosen = [gi for gi in order if groups[gi][1].kind == kind]
            for gi in chosen:
                if groups[gi][2]:
                    raise ScenarioError(f"{groups[gi][0]}: a {kind} output group cannot have inputs")
            nodes = [(groups[gi][1].fn, [], *self.state_slices[groups[gi][0]], list(enumerate(groups[gi][3])),
                      groups[gi][1].states) for gi in chosen]
            setattr(self, f"_{kind}", _generate(kind, [], nodes))
        self._constant(e.start_time, list(self._x0), self.vals)
        self._held(e.start_time, list(self._x0), self.vals)
        self._rhs = _generate("rhs", *self._plan(need), self.derivs)
        self._every = _generate("every", *self._plan(set(range(len(self.vals))), everything=True))

        # sampled controllers and events
        self.controllers = []
        for inst, form in self.forms.items():
            if form.sample_time is not None:
                names = form.SAMPLE_INPUTS
                self.controllers.append([inst, form, names, [self.slot[f"{inst}.{n}"] for n in names]])
        self._events = [te for form in self.forms.values() for te in form.events()]
        for target, sig in e.inputs.items():
            self._events += signal_events(sig.kind, sig.args)

        # recording: outputs by their slot, a connected or signal-driven input by its slot
        descriptions = {inst: SimpleNamespace(modelVariables=[SimpleNamespace(name=v.name, causality="input")
                                                              for v in a.INPUTS]
                                              + [SimpleNamespace(name=v.name, causality="output") for v in a.OUTPUTS])
                        for inst, a in self.adapters.items()}
        self.record = expand_outputs(e.outputs, system, descriptions, set(driven))
        self.units = {}
        for ref in self.record:
            inst, var = _split(ref)
            if inst not in self.forms:
                raise ScenarioError(f"unknown component {inst!r} in {ref!r}; valid: {', '.join(self.forms)}")
            if var in outputs[inst]:
                self.units[ref] = outputs[inst][var].unit
            elif var in inputs[inst]:
                if ref not in source and ref not in driven:
                    raise ScenarioError(f"{ref} is an input that nothing drives; record its source instead")
                self.units[ref] = inputs[inst][var].unit
            else:
                check(ref, "output")
        self.record_slots = [self.slot[r] for r in self.record]
        self._record = _generate("record", *self._plan(set(self.record_slots)))
        for c in self.controllers:
            c.append(_generate("sample", *self._plan(set(c[3]))))

    # --- set-up helpers -------------------------------------------------------------------------
    def _plan(self, need: set[int], everything: bool = False):
        """The signals and output groups, in evaluation order, that produce the slots ``need`` (each group
        storing only the outputs needed): the arguments of :func:`_generate`.  Constant and held groups are
        left out (their slots are set when the model is built and after each sample) unless ``everything``."""
        need = set(need)
        groups, chosen = self._groups, []
        for gi in reversed(self._order_list):
            _, g, in_slots, out_slots = groups[gi]
            if g.kind and not everything:         # constants and held outputs: already in their slots
                continue
            if need.intersection(out_slots):
                chosen.append(gi)
                need.update(in_slots)
        nodes = []
        for gi in reversed(chosen):
            inst, g, in_slots, out_slots = groups[gi]
            s, e = self.state_slices[inst]
            nodes.append((g.fn, in_slots, s, e, [(k, j) for k, j in enumerate(out_slots) if j in need], g.states))
        return [(j, fn) for j, fn in self.signals if j in need], nodes

    def _order(self, groups, producer) -> list[int]:
        """Groups in an order in which every group's inputs are produced before it (Kahn, stable)."""
        deps = [sorted({producer[j] for j in in_slots if j in producer}) for _, _, in_slots, _ in groups]
        done: list[int] = []
        placed = [False] * len(groups)
        while len(done) < len(groups):
            progress = False
            for gi in range(len(groups)):
                if not placed[gi] and all(placed[d] for d in deps[gi]):
                    placed[gi] = True
                    done.append(gi)
                    progress = True
            if not progress:
                loop = [f"{groups[gi][0]}.{'/'.join(groups[gi][1].outputs)}" for gi in range(len(groups))
                        if not placed[gi]]
                raise ScenarioError(f"algebraic loop through the direct feedthrough of {', '.join(loop)}: the "
                                    "one-ODE model needs a state or a sampled controller in every loop")
        return done

    # --- the model -----------------------------------------------------------------------------
    def x0(self) -> list[float]:
        return list(self._x0)

    def atol(self) -> np.ndarray:
        return self._atol

    def rhs_list(self, t: float, x: list) -> list[float]:
        """``dx/dt`` at ``(t, x)`` with the controllers' held outputs (``x`` a list of floats)."""
        return self._rhs(t, x, self.vals)

    def rhs(self, t: float, y) -> list[float]:
        return self._rhs(t, y.tolist(), self.vals)

    def evaluate(self, t: float, x, plan=None) -> list[float]:
        """The value slots at ``(t, x)``: those a generated ``plan`` computes, by default every one."""
        x = x.tolist() if isinstance(x, np.ndarray) else list(x)
        return (plan or self._every)(t, x, self.vals)

    def values(self, t: float, x) -> dict[str, float]:
        """``{instance.variable: value}`` of every output and input at ``(t, x)``."""
        vals = self.evaluate(t, x)
        return {ref: vals[j] for ref, j in self.slot.items()}

    def sample_controllers(self, t: float, x, due=None) -> None:
        """Take the samples due at ``t`` (every controller whose instant it is), all from the same values."""
        due = self.controllers if due is None else due
        inputs = []
        for inst, form, names, slots, plan in due:       # every sample from the values before any
            vals = self.evaluate(t, x, plan)
            inputs.append({n: vals[j] for n, j in zip(names, slots)})
        for c, values in zip(due, inputs):
            c[1].sample(t, values)
        self._held(t, list(x), self.vals)

    def _sample_instants(self, form) -> list[float]:
        t0, t1, ts = self.exp.start_time, self.exp.stop_time, form.sample_time
        return [t0 + k * ts for k in range(int(math.ceil((t1 - t0) / ts - 1e-9)))]

    def breakpoints(self) -> list[float]:
        t0, t1 = self.exp.start_time, self.exp.stop_time
        pts = {t0, t1}
        for _, form, *_ in self.controllers:
            ts, k = form.sample_time, 0
            while t0 + k * ts < t1 - 1e-12:
                pts.add(t0 + k * ts)
                k += 1
        for te in self._events:
            if t0 < te < t1:
                pts.add(te)
        return sorted(pts)

    def sample_plan(self) -> dict[float, list]:
        """``{instant: [controllers due]}``."""
        plan: dict[float, list] = {}
        for c in self.controllers:
            for ti in self._sample_instants(c[1]):
                plan.setdefault(ti, []).append(c)
        return plan

    def _record_grid(self) -> np.ndarray:
        e = self.exp
        dt = e.output_interval or e.step_size
        n = int(math.ceil((e.stop_time - e.start_time) / dt - 1e-9))
        return np.minimum(e.start_time + dt * np.arange(n + 1), e.stop_time)

    def simulate(self, rtol: float = 1e-9, method: str = "Radau", limits: dict[str, float] | None = None):
        """Integrate from start to stop time and record on the output grid (as ``scenarios.reference``)."""
        from .reference import ReferenceResult

        grid = self._record_grid()
        pts = self.breakpoints()
        plan = self.sample_plan()
        x = np.asarray(self.x0(), dtype=float)
        slots = self.record_slots
        rec = np.full((grid.size, len(slots)), np.nan)
        col = {r: i for i, r in enumerate(self.record)}
        nfev = 0
        first = pts[0] if pts[0] in plan else None
        if first is not None:
            self.sample_controllers(first, x, plan[first])
        record = self._record
        vals = self.evaluate(grid[0], x, record)
        rec[0] = [vals[j] for j in slots]
        gi = 1
        for a, b in zip(pts[:-1], pts[1:]):
            if a in plan and a != first:
                self.sample_controllers(a, x, plan[a])
            mask = (grid > a + 1e-12) & (grid <= b + 1e-12)
            t_rec = np.clip(grid[mask], a, b)
            t_eval = np.append(t_rec, b) if (t_rec.size == 0 or t_rec[-1] < b) else t_rec
            if x.size:
                sol = solve_ivp(self.rhs, (a, b), x, method=method, rtol=rtol, atol=self._atol, t_eval=t_eval)
                if not sol.success:
                    raise RuntimeError(f"reference integration failed at t = {a}: {sol.message}")
                nfev += sol.nfev
                ts, ys = sol.t, sol.y
            else:
                ts, ys = t_eval, np.zeros((0, t_eval.size))
            for j in range(t_rec.size):
                vals = self.evaluate(ts[j], ys[:, j], record)
                rec[gi + j] = [vals[k] for k in slots]
            gi += t_rec.size
            x = ys[:, -1] if ys.shape[1] else x
            if limits and any(np.nanmax(np.abs(rec[:gi, col[k]])) > bound for k, bound in limits.items()):
                return ReferenceResult(self._table(grid, rec), nfev, stopped_at=float(b))
        return ReferenceResult(self._table(grid, rec), nfev)

    def _table(self, grid: np.ndarray, rec: np.ndarray) -> np.ndarray:
        out = np.zeros(grid.size, dtype=[("time", "f8")] + [(r, "f8") for r in self.record])
        out["time"] = grid
        for i, r in enumerate(self.record):
            out[r] = rec[:, i]
        return out

    def simulate_fixed_step(self, h: float) -> np.ndarray:
        """Classical RK4 at fixed step ``h`` between the breakpoints; the final state (nothing recorded)."""
        pts = self.breakpoints()
        plan = self.sample_plan()
        x = [float(v) for v in self.x0()]
        rhs = self.rhs_list
        for a, b in zip(pts[:-1], pts[1:]):
            if a in plan:
                self.sample_controllers(a, x, plan[a])
            n = max(1, int(math.ceil((b - a) / h - 1e-9)))
            dt = (b - a) / n
            for i in range(n):
                x = rk4_step(lambda y, tt: rhs(tt, y), x, a + i * dt, dt)
        return np.asarray(x)
