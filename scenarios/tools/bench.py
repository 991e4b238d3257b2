"""``python -m scenarios bench``: co-simulation cost against the cheapest honest baseline.

For each reference scenario, in the same process:

* ``cosim_s`` -- wall time of the FMU co-simulation at the default steps;
* ``monolithic_s`` -- the same physics core integrated as one ODE by fixed-step
  RK4 (:func:`scenarios.reference.simulate_fixed_step`) at the plant step, or
  where that is unstable (the stiff force system: spool pole ~ -1.1e5 1/s,
  RK4 needs h*|lambda| < 2.78) at the largest stable step, stated;
* ``ratio`` = cosim_s / monolithic_s and ``rtf`` = simulated s per wall s.

Each timing is the best of ``repeat`` runs.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..catalogue import resolve_scenario
from ..reference import simulate_fixed_step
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
    mono = math.inf
    x_end = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        x_end = simulate_fixed_step(resolve_scenario(scenario, overrides), h)
        mono = min(mono, time.perf_counter() - t0)
    if x_end is None or not np.all(np.isfinite(x_end)):
        raise RuntimeError(f"{name}: the RK4 baseline is unstable at h = {h:g} s")
    return BenchLine(name, cosim, mono, h, note, e.stop_time - e.start_time, error)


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
        lines.append(f"fixed_cost_{label}: ms_per_20_step_run={1e3 * float(out.stdout.split()[-1]):.1f}")
    for line in lines:
        print(line, flush=True)
    return lines


def main(names: list[str] | None = None, fmu_dir: Path | None = None, repeat: int = 3) -> list[BenchLine]:
    lines = []
    for name in names or list(BENCHMARKS):
        line = bench_one(name, fmu_dir, repeat)
        print(line.line(), flush=True)
        lines.append(line)
    if not names:
        fixed_cost(fmu_dir)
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
