"""What a host loses when it connects only part of each port: ``python -m scenarios.tools.port_study``.

``python -m scenarios.tools.port_study [SCENARIO ...] [--json PATH] [--fmu-dir DIR] [--set key=value ...]
[--level NAME=SPEC ...] [--max-steps N]``

Every FMU port (:mod:`components.registry`) is a group of variables whose roles fall in the categories
``value``, ``point``, ``slope``, ``rate``, ``time`` and ``edge``.  Our runner connects all of them; a user of
another tool may connect only some.  For each scenario and each coupling level (:data:`LEVELS`: values and
operating points only, then with the slopes, then with rates and evaluation times, then everything) this
measures

(a) how many variables each port connection of the scenario's circuit uses at that level (from the registry,
    counted per port connection, and the distinct variable connections of the whole system);
(b) the error against the monolithic one-ODE reference (:func:`scenarios.reference.simulate_reference`): the
    largest ``|x - x_ref|`` of each headline signal over the run, divided by the signal's range in the
    reference, in %, at the scenario's communication step and at ten times it;
(c) the largest communication step of the grid :data:`GRID` (1, 2, 5 per decade from 1e-6 s to 1e-2 s) at
    which the run does not diverge, and the largest at which it also stays within :data:`TOLERANCE_PCT` %.
    The grid is scanned downwards from 1e-2 s (or from the smallest per-instance step of the experiment, a
    controller's sample period: above it the controller would sample at the plant step, which is another
    system than the reference; below it only the steps that divide that period) and stops at the first step
    within the tolerance, or before a run would take more than ``--max-steps`` communication steps (then the
    limit is reported as below the last step tried).
    A run *diverges* when an FMU step fails (``result.error``), a headline signal is not finite, or it leaves
    the reference's band [min, max] widened by :data:`DIVERGED_BANDS` times the reference's range on each side.

Cost: the machine this was written on has two cores shared by several jobs, so every run of the study is
short.  Each scenario is run on a *study window* (:data:`STUDY`): a shorter stop time that keeps the fast
hydraulic transient in which the coupling errors arise (the slow creep after it adds run time, not
information), or for a scenario with a quiet start, the same event moved earlier.  A scenario not listed runs
its first :data:`DEFAULT_WINDOW_STEPS` steps at its own step.  Every number (b) and (c) is on that window;
the window is printed and written to the JSON.  ``--set stop_time=...`` replaces it.

The levels are uniform (every port kind at the same categories, the master's ``coupling`` setting) unless a
``--level`` names categories per port kind: ``--level mixed=hydraulic:full,translational:zoh``, kinds not
named at ``full``.  Such a level is run by removing the left-out members' variable connections from the
system (the FMUs' inputs then keep their start values, as when the master drops them); the master's coupling
is then the union of the levels' categories, which decides whether the experiment's input signals drive their
rate companions (``valve.dvi_dt``).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from components.registry import CATEGORIES, FMUS, PORT_KINDS, coupling_categories

from ..catalogue import resolve_scenario
from ..model import ScenarioError

#: the four coupling levels: (name, the master's ``coupling``)
LEVELS = (
    ("zoh", "zoh"),
    ("+slope", "value+point+slope"),
    ("+slope+rate+time", "value+point+slope+rate+time"),
    ("full", "interface_jacobian"),
)
#: candidate communication steps [s]: 1, 2, 5 per decade from 1e-6 s to 1e-2 s (the 1-2-5 steps divide a
#: controller's 1 ms sample period and the scenarios' 0.1 ms step, so every run samples at the same instants
#: as the reference and is compared at the reference's own output instants)
GRID = tuple(round(m * 10.0 ** e, 12) for e in range(-6, -2) for m in (1, 2, 5)) + (1e-2,)
#: the accuracy limit of (c), % of each headline signal's range in the reference
TOLERANCE_PCT = 1.0
#: a run has diverged once a headline signal leaves the reference's [min, max] by this many ranges
DIVERGED_BANDS = 1.0
#: most communication steps one run of the step search may take (at 2-10 ms per step on a loaded machine, some
#: 40 s to 3 minutes)
MAX_SEARCH_STEPS = 20_000
#: a scenario not in STUDY runs its first this many steps (at its own step) as its study window
DEFAULT_WINDOW_STEPS = 2000

#: scenario -> (overrides of the study window, why)
STUDY: dict[str, tuple[dict, str]] = {
    "force_step": (dict(stop_time=0.05), "first 50 ms of 0.4 s: the step and the hydraulic transient; after it "
                                         "the force only creeps (1 % settling at 0.22 s)"),
    "position_pid": (dict(stop_time=0.1), "first 0.1 s of 0.5 s: the step, the hydraulic transient and 100 "
                                          "controller samples; after it the integral action creeps"),
    "cavitation_overrunning_load": (
        dict(pull_time=0.005, pull_end=0.007, stop_time=0.045),
        "the pull moved from 50 ms to 5 ms (the system rests until it starts: the reference is the same, "
        "shifted), stop 45 ms instead of 90 ms"),
    "position_servo": (dict(force_on=0.05, force_end=0.052, stop_time=0.1),
                       "the 10 mm step, its pressure surge and 100 controller samples, with the 2 kN load force "
                       "moved from 0.3 s to 50 ms; stop 0.1 s instead of 0.6 s"),
    "ppcv_motor": (dict(stop_time=0.3), "first 0.3 s of 2 s: the 30 rad/s step (2 % band at 0.13 s) and 60 "
                                        "controller samples; the load pulse is a slower, smaller transient"),
}


@dataclass
class Level:
    """A coupling level: the member categories connected for each port kind."""

    name: str
    categories: dict[str, frozenset[str]]   #: port kind -> categories
    coupling: str                            #: what the master gets

    @property
    def uniform(self) -> bool:
        return len({c for c in self.categories.values()}) == 1

    def describe(self) -> str:
        if self.uniform:
            return "+".join(c for c in CATEGORIES if c in next(iter(self.categories.values())))
        reduced = {k: c for k, c in self.categories.items() if c != frozenset(CATEGORIES)}
        return "; ".join(f"{k}: " + "+".join(c for c in CATEGORIES if c in cats) for k, cats in reduced.items()) + \
            "; other kinds: all"


def uniform_level(name: str, coupling: str) -> Level:
    cats = coupling_categories(coupling)
    return Level(name, {k: cats for k in PORT_KINDS}, coupling)


def parse_level(text: str) -> Level:
    """``NAME=SPEC``: SPEC a coupling (``zoh``, ``full``, ``value+point+slope``) or ``kind:coupling,...``."""
    name, sep, spec = text.partition("=")
    if not sep or not name.strip() or not spec.strip():
        raise ScenarioError(f"--level {text!r}: write NAME=COUPLING or NAME=kind:coupling,kind:coupling")

    def cats(c: str) -> frozenset[str]:
        c = c.strip()
        try:
            return coupling_categories("interface_jacobian" if c == "full" else c)
        except ValueError as exc:
            raise ScenarioError(f"--level {text!r}: {exc}") from None

    if ":" not in spec:
        cats(spec)
        return uniform_level(name.strip(), "interface_jacobian" if spec.strip() == "full" else spec.strip())
    per = {k: frozenset(CATEGORIES) for k in PORT_KINDS}
    for item in spec.split(","):
        kind, sep, c = item.partition(":")
        kind = kind.strip()
        if not sep or kind not in PORT_KINDS:
            raise ScenarioError(f"--level {text!r}: {item!r} is not kind:coupling (kinds: {', '.join(PORT_KINDS)})")
        per[kind] = cats(c)
    union = frozenset().union(*per.values())
    return Level(name.strip(), per, "+".join(c for c in CATEGORIES if c in union))


def default_levels() -> list[Level]:
    return [uniform_level(n, c) for n, c in LEVELS]


# --- (a) variables per port connection ----------------------------------------------------------------------
def input_roles(fmu: str) -> dict[str, tuple[str, str]]:
    """``{input: (port kind, category)}`` of FMU ``fmu``'s port members that are inputs."""
    spec = FMUS[fmu]
    inputs = {v.name for v in spec.inputs}
    out = {}
    for port in spec.ports:
        for role, var in port.members:
            if var in inputs:
                out[var] = (port.kind, port.port_kind.role(role).category)
    return out


def _end(ref: str, fmu_of: dict[str, str]):
    part, _, name = ref.strip().partition(".")
    spec = FMUS[fmu_of[part]]
    port = spec.port(name)
    if port is not None:
        return port
    return None   # a plain variable: a signal of one value member


def port_counts(resolved, level: Level) -> list[dict]:
    """Per port connection of the scenario's circuit: its kind and how many variables the level connects
    (the members both ends have, of the level's categories for that kind; members two work ports share are
    counted in each)."""
    fmu_of = {c.name: c.fmu for c in resolved.system.components}
    seen, rows = set(), []
    for text in dict.fromkeys(resolved.scenario.ports.values()):
        if text in seen:
            continue
        seen.add(text)
        a, b = (s.strip() for s in text.split("->"))
        pa, pb = _end(a, fmu_of), _end(b, fmu_of)
        if pa is None or pb is None:
            kind, total, used = "signal", 1, 1 if "value" in level.categories["signal"] else 0
        else:
            kind = pa.kind
            both = [r for r in PORT_KINDS[kind].roles if pa.variable(r.name) and pb.variable(r.name)]
            total = len(both)
            used = sum(r.category in level.categories[kind] for r in both)
        rows.append(dict(connection=text, kind=kind, variables=used, of=total))
    return rows


def keep(resolved, level: Level, dst: str) -> bool:
    """Whether the level connects the variable connection that drives input ``dst``."""
    inst, var = dst.split(".", 1)
    fmu = resolved.system.component(inst).fmu
    kind, cat = input_roles(fmu).get(var, ("signal", "value")) if fmu in FMUS else ("signal", "value")
    return cat in level.categories[kind]


def connection_count(resolved, level: Level) -> int:
    """Distinct variable connections of the system the level uses."""
    return sum(keep(resolved, level, c.dst) for c in resolved.system.connections)


# --- (b), (c) runs against the reference --------------------------------------------------------------------
@dataclass
class Outcome:
    step: float
    steps: int
    diverged: bool
    error_pct: float                 #: largest of the headline signals' errors (inf when diverged)
    errors_pct: dict[str, float] = field(default_factory=dict)
    wall_s: float = 0.0
    note: str = ""

    @property
    def within(self) -> bool:
        return not self.diverged and self.error_pct <= TOLERANCE_PCT


class ScenarioStudy:
    """The reference and the runs of one scenario on its study window."""

    def __init__(self, name: str, fmu_dir: Path | None, overrides: dict | None = None,
                 max_steps: int = MAX_SEARCH_STEPS, whole_run: bool = False):
        self.name = name
        self.fmu_dir = fmu_dir
        self.max_steps = max_steps
        base = resolve_scenario(name, {})
        window, why = STUDY.get(name, (None, "")) if not whole_run else ({}, "the whole run")
        if window is None:
            e = base.experiment
            stop = min(e.stop_time, e.start_time + DEFAULT_WINDOW_STEPS * e.step_size)
            window = {} if stop >= e.stop_time else dict(stop_time=stop)
            why = "the whole run" if not window else f"the first {DEFAULT_WINDOW_STEPS} steps"
        self.window = dict(window, **(overrides or {}))
        self.why = why if not overrides else f"{why}; with {overrides}"
        probe = resolve_scenario(name, self.window)
        self.h0 = probe.experiment.step_size
        self.stop = probe.experiment.stop_time - probe.experiment.start_time
        self.headline = list(probe.experiment.headline)
        self.h_max = min([GRID[-1], *probe.experiment.steps.values()])
        #: the grid steps at most h_max that divide every per-instance step (a controller then samples at
        #: its own instants, as in the reference, not at the first plant step after them)
        self.grid = [h for h in reversed(GRID) if h <= self.h_max * (1 + 1e-9)
                     and all(abs(hi / h - round(hi / h)) < 1e-6 for hi in probe.experiment.steps.values())]
        from ..reference import simulate_reference

        t = time.perf_counter()
        self.ref = simulate_reference(resolve_scenario(name, dict(self.window, output_interval=self.h0))).signals
        self.ref_wall = time.perf_counter() - t
        self._cache: dict[tuple[str, float], Outcome] = {}

    def resolved(self, level: Level, h: float):
        rs = resolve_scenario(self.name, dict(self.window, step_size=h, output_interval=max(h, self.h0),
                                              coupling=level.coupling))
        if not level.uniform:
            rs.scenario.system.connections = [c for c in rs.system.connections if keep(rs, level, c.dst)]
        return rs

    def run(self, level: Level, h: float) -> Outcome:
        key = (level.name, round(h, 15))
        if key in self._cache:
            return self._cache[key]
        from ..run import simulate

        rs = self.resolved(level, h)
        t = time.perf_counter()
        result = simulate(rs, self.fmu_dir)
        wall = time.perf_counter() - t
        errors, diverged, note = {}, result.error is not None, result.error or ""
        sig = result.signals
        for col in self.headline:
            ref = self.ref[col]
            lo, hi, rng = float(np.nanmin(ref)), float(np.nanmax(ref)), float(np.ptp(ref))
            x = sig[col] if sig.size else np.array([np.nan])
            if not np.all(np.isfinite(x)) or (sig.size and rng > 0 and (
                    np.max(x) > hi + DIVERGED_BANDS * rng or np.min(x) < lo - DIVERGED_BANDS * rng)):
                diverged = True
                note = note or f"{col} leaves the reference's band"
            if sig.size and np.all(np.isfinite(x)):
                b = np.interp(sig["time"], self.ref["time"], ref)
                errors[col] = float(np.max(np.abs(x - b)) / rng * 100.0) if rng > 0 else 0.0
            else:
                errors[col] = math.inf
        worst = math.inf if diverged else max(errors.values(), default=0.0)
        out = Outcome(h, result.steps, diverged, worst, errors, wall, note)
        self._cache[key] = out
        return out

    def search(self, level: Level) -> dict:
        """Scan :data:`GRID` downwards from :attr:`h_max`; stop at the first step within the tolerance.

        The largest *stable* step is the largest step tried below the smallest one that diverged (a coarse
        step takes only a few steps in the window, too few for an instability to grow, and a plain cut can
        have an unstable band between stable steps): every step tried below it was stable."""
        grid = self.grid
        within = None
        tried = []
        stopped = ""
        for h in grid:
            if self.stop / h > self.max_steps:
                stopped = f"the next step {h:g} s would take {self.stop / h:.0f} steps (> {self.max_steps})"
                break
            o = self.run(level, h)
            tried.append(o)
            if o.within:
                within = h
                break
        diverged = [o.step for o in tried if o.diverged]
        below = [o.step for o in tried if not diverged or o.step < min(diverged)]
        stable = max(below) if below else None
        top = grid[0] if grid else None
        return dict(largest_stable=stable, largest_within=within, capped_at=top, diverged_at=diverged,
                    stable_is_cap=stable == top, within_is_cap=within == top, search_stopped=stopped,
                    smallest_tried=tried[-1].step if tried else None,
                    tried=[asdict(o) for o in tried])

    def study(self, level: Level) -> dict:
        t = time.perf_counter()
        rs = resolve_scenario(self.name, dict(self.window, coupling=level.coupling))
        at = self.run(level, self.h0)
        at10 = self.run(level, 10 * self.h0)
        found = self.search(level)
        return dict(level=level.name, categories=level.describe(), coupling=level.coupling,
                    ports=port_counts(rs, level), connections=connection_count(rs, level),
                    at_step=asdict(at), at_10x=asdict(at10), **found, wall_s=time.perf_counter() - t)


def study_scenario(name: str, fmu_dir: Path | None = None, levels: list[Level] | None = None,
                   overrides: dict | None = None, max_steps: int = MAX_SEARCH_STEPS, log=None,
                   whole_run: bool = False) -> dict:
    """The study of one scenario (a JSON-able dict); ``whole_run``: also (b) on the scenario's whole run."""
    t = time.perf_counter()
    s = ScenarioStudy(name, fmu_dir, overrides, max_steps)
    w = ScenarioStudy(name, fmu_dir, overrides, max_steps, whole_run=True) if whole_run else None
    out = dict(scenario=name, window=s.window, window_why=s.why, stop_time=s.stop, step_size=s.h0,
               grid_max=s.h_max, headline=s.headline, reference_wall_s=s.ref_wall, levels=[],
               whole_run_stop_time=w.stop if w else None)
    for level in levels or default_levels():
        r = s.study(level)
        if w is not None:
            t1 = time.perf_counter()
            r["whole_run"] = dict(at_step=asdict(w.run(level, w.h0)), at_10x=asdict(w.run(level, 10 * w.h0)))
            r["wall_s"] += time.perf_counter() - t1
        out["levels"].append(r)
        if log:
            log(f"{name} {level.name}: {_pct(r['at_step'])} at h, {_pct(r['at_10x'])} at 10 h, stable up to "
                f"{_step(r['largest_stable'], r['stable_is_cap'], r)}, within {TOLERANCE_PCT:g} % up to "
                f"{_step(r['largest_within'], r['within_is_cap'], r)} ({r['wall_s']:.0f} s)")
    out["wall_s"] = time.perf_counter() - t
    return out


# --- report --------------------------------------------------------------------------------------------------
def _pct(o: dict) -> str:
    if o["diverged"]:
        return "diverges"
    e = o["error_pct"]
    return f"{e:.2g}" if e < 0.01 else f"{e:.3f}" if e < 1 else f"{e:.3g}"


def _step(h, is_cap: bool, r: dict) -> str:
    if h is None:
        below = r.get("smallest_tried")
        return f"< {below:g} s" if below else "-"
    return f">= {h:g} s" if is_cap else f"{h:g} s"


def _ports(rows: list[dict]) -> str:
    groups: dict[tuple[str, int, int], list[str]] = {}
    for r in rows:
        groups.setdefault((r["kind"], r["variables"], r["of"]), []).append(r["connection"])
    return "; ".join(f"{k} {used}/{of}" + (f" (x{len(c)})" if len(c) > 1 else "")
                     for (k, used, of), c in groups.items())


def markdown(studies: list[dict]) -> str:
    lines = []
    for s in studies:
        full = next((r for r in s["levels"] if r["coupling"] == "interface_jacobian"), None)
        lines += [f"### {s['scenario']}", "",
                  f"Window: {s['window'] or 'the whole run'} ({s['window_why']}); step h = {s['step_size']:g} s; "
                  f"error = max |x - x_ref| / range(x_ref) over the headline signals ({', '.join(s['headline'])}); "
                  f"grid scanned from {s['grid_max']:g} s down.", "",
                  "| level | categories | variables per port connection (used/all) | variable connections | "
                  "error at h [%] | error at 10 h [%] | diverges at [s] | largest stable step | largest step within "
                  f"{TOLERANCE_PCT:g} % | steps for the window | cost vs full |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        whole = all("whole_run" in r for r in s["levels"])
        if whole:
            lines[-2] = lines[-2].replace("| error at 10 h [%] |", f"| error at 10 h [%] | whole run "
                                          f"({s['whole_run_stop_time']:g} s): at h, at 10 h [%] |")
            lines[-1] += "---|"
        for r in s["levels"]:
            h = r["largest_within"]
            steps = f"{math.ceil(s['stop_time'] / h - 1e-9)}" if h else "-"
            cost = "-"
            if h and full and full["largest_within"]:
                ratio = full["largest_within"] / h
                cost = f"{ratio:.3g} x" + ("" if not full["within_is_cap"] else " (both at the grid's top)"
                                           if r["within_is_cap"] else " (at least)")
            lines.append(f"| {r['level']} | {r['categories']} | {_ports(r['ports'])} | {r['connections']} | "
                         f"{_pct(r['at_step'])} | {_pct(r['at_10x'])} | "
                         + (f"{_pct(r['whole_run']['at_step'])}, {_pct(r['whole_run']['at_10x'])} | " if whole else "")
                         + f"{', '.join(f'{h:g}' for h in r['diverged_at']) or '-'} | "
                         f"{_step(r['largest_stable'], r['stable_is_cap'], r)} | "
                         f"{_step(r['largest_within'], r['within_is_cap'], r)} | {steps} | {cost} |")
        lines += ["", f"({s['wall_s']:.0f} s of wall time, reference {s['reference_wall_s']:.1f} s.)", ""]
    return "\n".join(lines)


def _finite(x):
    """JSON without Infinity/NaN: a diverged run's error is written as null."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.tools.port_study", description=__doc__.split("\n")[0])
    ap.add_argument("scenarios", nargs="*", default=list(STUDY), help="scenarios (default: %(default)s)")
    ap.add_argument("--json", type=Path, help="write the numbers to this file")
    ap.add_argument("--fmu-dir", type=Path, default=None, help="folder of the FMUs (default: fmus/)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override of the study window (stop_time, a named parameter ...), for every scenario")
    ap.add_argument("--level", action="append", default=[], metavar="NAME=SPEC",
                    help="a coupling level instead of the four default ones (repeatable): NAME=zoh, "
                         "NAME=value+point+slope, NAME=full or NAME=hydraulic:full,translational:zoh")
    ap.add_argument("--whole-run", action="store_true",
                    help="also measure (b) on each scenario's whole run (its own stop time; slower)")
    ap.add_argument("--max-steps", type=int, default=MAX_SEARCH_STEPS,
                    help="most communication steps of one run of the step search (default: %(default)s)")
    args = ap.parse_args(argv)
    try:
        overrides = {}
        for item in args.set:
            k, sep, v = item.partition("=")
            if not sep:
                raise ScenarioError(f"--set {item!r}: write KEY=VALUE")
            overrides[k.strip()] = v.strip()
        levels = [parse_level(x) for x in args.level] or default_levels()
        log = lambda m: print(m, file=sys.stderr, flush=True)   # noqa: E731
        studies = [study_scenario(n, args.fmu_dir, levels, overrides, args.max_steps, log, args.whole_run)
                   for n in args.scenarios]
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    print(f"Port study, {stamp}: python -m scenarios.tools.port_study {' '.join(argv or sys.argv[1:])}".rstrip())
    print()
    print(markdown(studies))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        data = dict(date=stamp, tolerance_pct=TOLERANCE_PCT, grid=GRID, diverged_bands=DIVERGED_BANDS,
                    max_search_steps=args.max_steps, studies=studies)
        args.json.write_text(json.dumps(_finite(data), indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
