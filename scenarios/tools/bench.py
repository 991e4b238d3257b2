"""``python -m scenarios bench``: co-simulation cost against the cheapest honest baseline.

For each reference scenario, in the same process:

* ``cosim_s`` -- wall time of the FMU co-simulation at the default steps;
* ``monolithic_s`` -- the same physics core integrated as one ODE by fixed-step
  RK4 at the plant step -- the cheaper of the paper's hand-coupled form
  (:func:`scenarios.reference.hand_coupled_fixed_step`) and the generic one ODE
  (:func:`scenarios.reference.simulate_fixed_step`), named in the line -- or
  where that is unstable (the stiff force system: spool pole ~ -1.1e5 1/s,
  RK4 needs h*|lambda| < 2.78) at the largest stable step, stated;
* ``ratio`` = cosim_s / monolithic_s and ``rtf`` = simulated s per wall s.

Each timing is the best of ``repeat`` runs (the peers' runs, tens of ms each, the best of as many more as fit
in a second, at most 20, for every host alike).  The whole bench (no names) then prints the fixed cost of a short
run, the side-by-side run of the same exported .ssp in our master, libcosim and Ecos (optional imports:
"not installed" when missing), and each target of issue 23 with its measured figure.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..catalogue import resolve_scenario
from ..reference import hand_coupled_fixed_step, simulate_fixed_step
from ..run import simulate

#: scenario -> (overrides, baseline RK4 step [s] or None for the plant step, why)
BENCHMARKS = {
    "velocity_step": ({}, None, "plant step"),
    "force_step": ({}, 2.0e-5, "largest stable RK4 step below the spool limit 2.5e-5 s"),
    # ten times the paper's exchange step (the FMUs still sub-step at the paper's 0.1 ms RK4), with its
    # error against the monolithic Radau run
    "velocity_step@1ms": ({"step_size": 1e-3, "output_interval": 1e-3}, 1e-4, "paper's RK4 step 1e-4 s"),
}


@dataclass
class BenchLine:
    name: str
    cosim_s: float
    monolithic_s: float
    baseline_step: float
    baseline_note: str
    sim_time: float
    error: float | None = None     #: max error / range of the headline signals against Radau (if measured)

    @property
    def ratio(self) -> float:
        return self.cosim_s / self.monolithic_s

    @property
    def rtf(self) -> float:
        return self.sim_time / self.cosim_s

    def line(self) -> str:
        err = "" if self.error is None else f" error={self.error:.2e}"
        return (f"{self.name}: cosim_s={self.cosim_s:.3f} monolithic_s={self.monolithic_s:.3f} "
                f"ratio={self.ratio:.2f} rtf={self.rtf:.2f}{err} "
                f"(baseline RK4 h={self.baseline_step:g} s, {self.baseline_note})")


def headline_error(resolved, result) -> float:
    """Max error / range over the headline signals against the monolithic Radau run of the same settings."""
    from ..reference import simulate_reference

    ref = simulate_reference(resolved).signals
    return max(float(np.max(np.abs(result[c] - np.interp(result.time, ref["time"], ref[c]))) / np.ptp(ref[c]))
               for c in resolved.experiment.headline if np.ptp(ref[c]) > 0)


def bench_one(name: str, fmu_dir: Path | None = None, repeat: int = 3) -> BenchLine:
    overrides, h_base, note = BENCHMARKS[name]
    scenario = name.split("@", 1)[0]
    resolved = resolve_scenario(scenario, overrides)
    e = resolved.experiment
    h = h_base or e.step_size
    cosim = math.inf
    for _ in range(repeat):
        r = simulate(resolved, fmu_dir)
        if r.error:
            raise RuntimeError(r.error)
        cosim = min(cosim, r.wall_time)
    error = headline_error(resolved, r) if "@" in name else None
    # the cheaper of the two monolithic forms: the paper's hand-coupled one (if the scenario has one) and the
    # generic one ODE, each the best of ``repeat``
    baselines = {"one ODE": simulate_fixed_step}
    if resolved.scenario.reference:
        baselines["hand-coupled"] = hand_coupled_fixed_step
    best = {}
    for label, fn in baselines.items():
        mono = math.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            x_end = fn(resolve_scenario(scenario, overrides), h)
            mono = min(mono, time.perf_counter() - t0)
        if not np.all(np.isfinite(x_end)):
            raise RuntimeError(f"{name}: the RK4 baseline ({label}) is unstable at h = {h:g} s")
        best[label] = mono
    label = min(best, key=best.get)
    return BenchLine(name, cosim, best[label], h, f"{note}, {label}", e.stop_time - e.start_time, error)


FIXED_COST_SCRIPT = """
import sys, time
from scenarios.instances import POOL
from scenarios.run import run
POOL.enabled = sys.argv[1] == "1"
fmus = sys.argv[2] or None
def once():
    r = run("velocity_step", fmu_dir=fmus, stop_time=20 * 1e-4)
    if r.error:
        raise SystemExit(r.error)
once()
best = float("inf")
for _ in range(int(sys.argv[3])):
    t0 = time.perf_counter()
    once()
    best = min(best, time.perf_counter() - t0)
print(best)
"""


def fixed_cost(fmu_dir: Path | None = None, repeat: int = 20) -> list[str]:
    """Cost of a 20-step velocity_step run (5 FMUs), best of ``repeat``, in three set-ups, each in a
    fresh process: every run instantiates and frees with pythonfmu alone (the guard's pool off:
    ``HYDROSERVO_INSTANCE_POOL=0``), with the guard's pool of freed instances, and with the runner
    keeping its instances and resetting them (the default)."""
    import os
    import subprocess
    import sys

    setups = [("instantiate_free_pythonfmu_only", "0", "0"), ("instantiate_free_guard_pool", "0", ""),
              ("reset_kept_instances", "1", "")]
    lines = []
    for label, keep, guard_pool in setups:
        env = dict(os.environ, HYDROSERVO_INSTANCE_POOL=guard_pool) if guard_pool else dict(os.environ)
        out = subprocess.run([sys.executable, "-c", FIXED_COST_SCRIPT, keep, str(fmu_dir or ""), str(repeat)],
                             capture_output=True, text=True, env=env, check=True)
        ms = 1e3 * float(out.stdout.split()[-1])
        FIXED_COST_MS[label] = ms
        lines.append(f"fixed_cost_{label}: ms_per_20_step_run={ms:.1f}")
    for line in lines:
        print(line, flush=True)
    return lines


#: the last :func:`fixed_cost` figures, ms per 20-step run by set-up
FIXED_COST_MS: dict[str, float] = {}
#: the last :func:`peers` figures: scenario -> fastest peer's time / ours
PEER_FACTORS: dict[str, float] = {}


def targets(lines: list[BenchLine]) -> list[str]:
    """Issue 23's targets, each with the figure this bench measured (``met`` or ``not met``)."""
    by_name = {b.name: b for b in lines}
    out = []

    def verdict(ok: bool) -> str:
        return "met" if ok else "not met"

    for name, bound in (("velocity_step", 1.3), ("force_step", 0.5)):
        if name in by_name:
            r = by_name[name].ratio
            out.append(f"target {name} ratio <= {bound:g}: {r:.2f} {verdict(r <= bound)}")
    for name, factor in PEER_FACTORS.items():
        out.append(f"target {name} same .ssp, fastest peer / ours >= 3: {factor:.2f} {verdict(factor >= 3.0)}")
    if "reset_kept_instances" in FIXED_COST_MS:
        ms = FIXED_COST_MS["reset_kept_instances"]
        out.append(f"target fixed cost of a 20-step velocity_step run (instances kept) <= 3 ms: {ms:.1f} ms "
                   f"{verdict(ms <= 3.0)}")
    out.append("target 200 short runs on 2 workers >= 2x the rate before issue 23: `bench --sweep 200 --against "
               "70d43cf` measures it against the code before, pair by pair (docs/performance.md)")
    for line in out:
        print(line, flush=True)
    return out


def main(names: list[str] | None = None, fmu_dir: Path | None = None, repeat: int = 3) -> list[BenchLine]:
    lines = []
    for name in names or list(BENCHMARKS):
        line = bench_one(name, fmu_dir, repeat)
        print(line.line(), flush=True)
        lines.append(line)
    if not names:
        fixed_cost(fmu_dir)
        peers(fmu_dir, repeat)
        targets(lines)
    return lines


def rhs_rates(names: tuple[str, ...] = ("force_step", "velocity_step"), calls: int = 2000,
              repeat: int = 15) -> list[str]:
    """Right-hand-side calls per second of the one-ODE model (``scenarios.one_ode``) and of the papers'
    hand-coupled references (``ChoReference``, ``KimReference``) at the same state, on the solver's numpy
    arrays (Radau) and on plain lists (the RK4 baseline); best of ``repeat`` interleaved runs of ``calls``,
    in CPU time of this process (on a shared machine the wall time mostly measures the other processes)."""
    from ..reference import hand_coupled_model, reference_model

    lines = []
    for name in names:
        old, new = hand_coupled_model(resolve_scenario(name)), reference_model(resolve_scenario(name))
        x = np.asarray(new.x0(), float) + 3.0 * new.atol()
        if old.controller is not None:
            old.sample_controller(0.0, x)
            new.sample_controllers(0.0, x)
        u = old.u_held if old.controller is not None else old.command(0.01)
        xl = x.tolist()
        cases = {"hand_array": lambda: old.rhs(0.01, x, u), "one_ode_array": lambda: new.rhs(0.01, x),
                 "hand_list": lambda: old.rhs(0.01, xl, u), "one_ode_list": lambda: new.rhs_list(0.01, xl)}
        best = dict.fromkeys(cases, math.inf)
        for _ in range(repeat):
            for key, f in cases.items():
                t0 = time.process_time()
                for _ in range(calls):
                    f()
                best[key] = min(best[key], time.process_time() - t0)
        rate = {k: calls / v for k, v in best.items()}
        lines.append(f"rhs_{name}: " + " ".join(f"{k}={v:.0f}/s" for k, v in rate.items())
                     + f" one_ode/hand array={rate['one_ode_array'] / rate['hand_array']:.2f}"
                     f" list={rate['one_ode_list'] / rate['hand_list']:.2f}")
    for line in lines:
        print(line, flush=True)
    return lines


def serial_runs_per_s(points: list[dict], fmu_dir: Path | None = None, name: str = "velocity_step") -> float:
    """Runs per second of the same points run one after another in this process (instances warm): the
    baseline a cluster's throughput is divided by."""
    from .sweep import run_one
    from ..run import DEFAULT_FMU_DIR

    folder = Path(fmu_dir or DEFAULT_FMU_DIR)
    run_one(name, points[0], folder)                        # instantiation and imports are not counted
    t0 = time.perf_counter()
    for p in points[1:]:
        run_one(name, p, folder)
    return (len(points) - 1) / (time.perf_counter() - t0)


def bench_sweep(runs: int = 200, fmu_dir: Path | None = None, workers: tuple[int, ...] = (1, 2),
                stop_time: float = 0.02) -> list[str]:
    """Throughput of a ``runs``-point sweep (velocity_step, ``stop_time`` each) on 1 and on 2 local workers,
    with each worker's RSS growth; cluster start-up is not counted.  Each rate is also given as a ratio to
    the same runs in this process, one after another (``per_serial``: 1.0 per worker is the ideal)."""
    import tempfile

    from .sweep import make_client, run_sweep

    points = [dict(stop_time=stop_time, reference=10.0 + 0.5 * i) for i in range(runs)]
    serial = serial_runs_per_s(points[:max(2, runs // 4)], fmu_dir)
    rates = {}
    lines = [f"serial_{stop_time:g}s_runs_in_this_process: runs_per_s={serial:.2f}"]
    for n in workers:
        client, cluster = make_client(n, None)
        try:
            with tempfile.TemporaryDirectory() as tmp:
                res = run_sweep("velocity_step", points, Path(tmp), fmu_dir=fmu_dir, progress=False, client=client)
        finally:
            client.close()
            cluster.close()
        rates[n] = res.runs_per_s
        growth = max((b - a for a, b in res.worker_rss_mb.values()), default=float("nan"))
        lines.append(f"sweep_{runs}_runs_of_{stop_time:g}s_{n}_workers: runs_per_s={res.runs_per_s:.2f} "
                     f"per_serial={res.runs_per_s / serial:.2f} wall_s={res.wall_s:.1f} "
                     f"worker_rss_growth_mb={growth:.1f}")
    if 1 in rates and len(rates) > 1:
        top = max(workers)
        lines.append(f"sweep_speedup_{top}_vs_1_workers: {rates[top] / rates[1]:.2f}")
    for line in lines:
        print(line, flush=True)
    return lines


#: the peers' runs (issue 23's table): scenario, simulated time [s]
PEER_RUNS = {"velocity_step": 1.0, "force_step": 0.4}


def _ours_on_export(resolved, fmu_dir: Path | None) -> float:
    """Our master on the exported system (a SignalSource FMU per input signal), every FMU in one Jacobi group at
    the plant step, as the peers step the .ssp: the run's wall time (initialisation and steps, as theirs)."""
    from ..master import Master
    from ..model import Experiment
    from ..run import DEFAULT_FMU_DIR
    from .interop import exported_structure

    e = resolved.experiment
    structure = exported_structure(resolved)
    exp = Experiment(stop_time=e.stop_time, step_size=e.step_size, start_time=e.start_time,
                     order=[[c.name for c in structure.components]], outputs=list(e.headline))
    r = Master(structure, exp, Path(fmu_dir or DEFAULT_FMU_DIR), coupling=resolved.coupling).run()
    if r.error:
        raise RuntimeError(r.error)
    return r.wall_time


def _libcosim_time(ssp: Path, step_size: float, stop_time: float) -> float:
    """libcosim (libcosimpy) on the exported .ssp: the wall time of ``simulate_until`` (initialisation and steps;
    loading the FMUs not counted)."""
    import tempfile
    import zipfile

    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)       # its debug log is one line per FMI call
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
        h_ns = int(round(step_size * 1e9))
        ex = CosimExecution.from_ssp_file(str(Path(tmp)), step_size=h_ns)
        t0 = time.perf_counter()
        if not ex.simulate_until(int(round(stop_time / step_size)) * h_ns):
            raise RuntimeError("libcosim simulation failed")
        wall = time.perf_counter() - t0
        del ex
    return wall


def _ecos_time(ssp: Path, step_size: float, stop_time: float) -> float:
    """Ecos (``ecospy``, the C++ master of the pythonfmu authors) on the exported .ssp: the wall time of
    ``init`` and ``step_until`` (loading the FMUs not counted)."""
    import shutil
    import tempfile

    from ecospy import EcosSimulation

    # Ecos unpacks the .ssp into <tmp>/ecos_ssp_<uuid> and leaves it there (ecospy 0.x): remove what it adds.
    tmp = Path(tempfile.gettempdir())
    before = set(tmp.glob("ecos_ssp_*"))
    try:
        with EcosSimulation(step_size=step_size, ssp_path=str(ssp)) as sim:
            t0 = time.perf_counter()
            sim.init()
            sim.step_until(stop_time)
            wall = time.perf_counter() - t0
            sim.terminate()
    finally:
        for left in set(tmp.glob("ecos_ssp_*")) - before:
            shutil.rmtree(left, ignore_errors=True)
    return wall


def _best_in_turn(runs: dict, repeat: int, budget_s: float = 1.0, cap: int = 20, fatal: tuple = ()) -> dict:
    """Each of ``runs`` (name -> a function returning its wall time) run once per round, in turn, the round's
    order rotated; rounds go on to at least ``repeat``, and more while all the runs took less than ``budget_s``
    per host in all (at most ``cap``); each host's least time.  In turn, because a shared machine's speed moves
    by tens of percent over seconds: hosts timed one after the other in blocks each see a different machine,
    and their ratio moves with it (force_step's ratio against Ecos ranged 1.96-3.67 over ten benches timed in
    blocks).  A run that raises is dropped from the rounds (and from the budget): its entry is the exception;
    one named in ``fatal`` raises at once."""
    best: dict = {name: math.inf for name in runs}
    live = list(runs)
    spent = 0.0
    rounds = 0
    while live and (rounds < repeat or (spent < budget_s * len(live) and rounds < cap)):
        k = rounds % len(live)
        for name in live[k:] + live[:k]:
            try:
                t = runs[name]()
            except Exception as exc:           # a peer's own failure is reported, not fatal to the bench
                if name in fatal:
                    raise
                best[name] = exc
                continue
            spent += t
            best[name] = min(best[name], t)
        live = [n for n in live if not isinstance(best[n], Exception)]
        rounds += 1
    return best


def peers(fmu_dir: Path | None = None, repeat: int = 3) -> list[str]:
    """Issue 23's side-by-side table: each scenario exported as one .ssp and stepped at the plant step by our
    master, libcosim and Ecos in this process, in turn round by round, each host's best of at least ``repeat``
    runs (:func:`_best_in_turn`); a peer that is not installed (an optional import) prints "not installed", one
    that fails prints why in one line."""
    import importlib.util
    import tempfile

    from ..run import DEFAULT_FMU_DIR
    from .interop import export_ssp

    runners = {"libcosim": ("libcosimpy", _libcosim_time), "ecos": ("ecospy", _ecos_time)}
    lines = []
    for name, stop in PEER_RUNS.items():
        resolved = resolve_scenario(name, {"stop_time": stop})
        h = resolved.experiment.step_size
        with tempfile.TemporaryDirectory() as tmp:
            ssp = export_ssp(name, Path(tmp), {"stop_time": stop}, Path(fmu_dir or DEFAULT_FMU_DIR))
            runs = {"ours": lambda: _ours_on_export(resolved, fmu_dir)}
            missing = []
            for peer, (module, fn) in runners.items():
                if importlib.util.find_spec(module) is None:
                    missing.append(peer)
                else:
                    runs[peer] = lambda fn=fn: fn(ssp, h, stop)
            best = _best_in_turn(runs, repeat, fatal=("ours",))
        ours = best["ours"]
        parts = [f"ours_s={ours:.3f}"]
        fastest = math.inf
        for peer in runners:
            t = best.get(peer)
            if peer in missing:
                parts.append(f"{peer}=not installed")
            elif isinstance(t, Exception):
                parts.append(f"{peer}=failed ({type(t).__name__}: {str(t)[:120]})")
            else:
                fastest = min(fastest, t)
                parts.append(f"{peer}_s={t:.3f} ({t / ours:.1f}x)")
        verdict = ""
        if fastest < math.inf:
            PEER_FACTORS[name] = fastest / ours
            verdict = f" fastest_peer/ours={fastest / ours:.2f} (target >= 3)"
        lines.append(f"peers_{name}_{stop:g}s: " + " ".join(parts) + verdict)
    for line in lines:
        print(line, flush=True)
    return lines
