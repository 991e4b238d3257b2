"""Python API: run a scenario, write its CSV, metadata and plot.

>>> from scenarios import run
>>> result = run("force_p_control", Kp=2.7e-3)     # doctest: +SKIP
>>> result["cylinder.F"][-1]                         # doctest: +SKIP
"""
from __future__ import annotations

import csv
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .catalogue import ResolvedScenario, resolve_scenario
from . import files
from .hooks import hook
from .master import CosimResult, Master, RunInterrupted
from .model import Scenario, ScenarioError

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FMU_DIR = ROOT / "fmus"

#: display conversion for plots and reports only (the data stay SI)
DISPLAY = {"Pa": ("bar", 1e-5), "m": ("mm", 1e3), "m/s": ("mm/s", 1e3), "m3/s": ("L/min", 6e4)}


class Progress:
    """Progress of a run, a reproduction or a study.

    In a terminal or a notebook: a tqdm bar (``tqdm.auto``) that appears once the work has taken ``delay``
    seconds.  Anywhere else (a log, CI output): one plain line at every 10 %, never a carriage return.
    Call it with the finished fraction, or give ``total`` and call :meth:`advance` with units done."""

    def __init__(self, label: str, stream=None, delay: float = 1.0, total: int | None = None):
        self.label, self.stream, self.delay = label, stream or sys.stderr, delay
        self.total, self.done = total or 1000, 0
        self.fraction_mode = total is None
        self.t0 = time.perf_counter()
        self.next_pct = 10
        interactive = "ipykernel" in sys.modules or (hasattr(self.stream, "isatty") and self.stream.isatty())
        self.bar = None
        if interactive:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=self.total, desc=label, file=self.stream, delay=delay, leave=True,
                            unit="" if self.fraction_mode else " runs",
                            bar_format="{l_bar}{bar}| {elapsed}<{remaining}" if self.fraction_mode else None)

    def __call__(self, fraction: float) -> None:
        self._to(int(round(min(1.0, max(0.0, fraction)) * self.total)))

    def advance(self, n: int = 1) -> None:
        self._to(self.done + n)

    def _to(self, done: int) -> None:
        step, self.done = done - self.done, done
        if self.bar is not None:
            self.bar.update(step)
            if done >= self.total:
                self.close()
            return
        elapsed = time.perf_counter() - self.t0
        pct = 100.0 * done / self.total
        if pct + 1e-9 < self.next_pct or elapsed < self.delay:
            return
        while self.next_pct <= pct + 1e-9:
            self.next_pct += 10
        eta = elapsed / done * (self.total - done) if done else math.inf
        what = "" if self.fraction_mode else f" ({done}/{self.total})"
        self.stream.write(f"{self.label}: {pct:.0f} %{what}, {elapsed:.1f} s, eta {eta:.1f} s\n")
        self.stream.flush()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _add_derived(resolved: ResolvedScenario, result: CosimResult) -> CosimResult:
    """Columns that are not FMU outputs: the scenario's ``derived`` hook (:mod:`scenarios.hooks`), if any."""
    fn = hook(resolved.scenario, "derived")
    return fn(resolved, result) if fn is not None else result


def simulate(resolved: ResolvedScenario, fmu_dir: Path | None = None, progress=None, stop=None) -> CosimResult:
    """Co-simulate a resolved scenario with the FMUs in ``fmu_dir`` (default ``fmus/``).

    ``stop``: a :class:`scenarios.files.StopFlag` polled between steps; stopped (or on Ctrl-C) it raises
    :class:`~scenarios.master.RunInterrupted` holding every row up to then."""
    hook(resolved.scenario, "derived")              # a hook that cannot be imported: refused before the run
    master = Master(resolved.system, resolved.experiment, Path(fmu_dir or DEFAULT_FMU_DIR), resolved.coupling)
    try:
        result = master.run(progress=progress, stop=stop)
    except RunInterrupted as exc:
        exc.result.meta.update(scenario=resolved.scenario.name, settings=resolved.values)
        _add_derived(resolved, exc.result)
        raise
    result.meta.update(scenario=resolved.scenario.name, settings=resolved.values)
    return _add_derived(resolved, result)


def simulate_one_ode(resolved: ResolvedScenario, rtol: float = 1e-9) -> CosimResult:
    """The scenario's circuit as one ODE (:mod:`scenarios.one_ode`: the FMUs' continuous forms coupled by the
    connections, Radau at ``rtol``) instead of the co-simulation: the same columns, units and derived signals,
    the limit of the co-simulation as the step goes to zero.  No FMU is loaded; ``coupling``, ``order`` and
    the communication steps do not apply (``output_interval`` or ``step_size`` still sets the rows).
    ``steps`` is 0; the meta says ``model: one_ode`` and the number of right-hand-side evaluations."""
    from .one_ode import OneODE

    t0 = time.perf_counter()
    model = OneODE(resolved)
    error, nfev = None, 0
    try:
        res = model.simulate(rtol=rtol)
        signals, nfev = res.signals, res.nfev
    except (RuntimeError, ArithmeticError, ValueError) as exc:
        error = f"one-ODE integration failed: {exc}"
        signals = np.zeros(0, dtype=[("time", "f8")] + [(r, "f8") for r in model.record])
    result = CosimResult(signals, dict(model.units), error=error, wall_time=time.perf_counter() - t0,
                         meta=dict(model="one_ode", rhs_evaluations=nfev, rtol=rtol))
    result.meta.update(scenario=resolved.scenario.name, settings=resolved.values)
    return _add_derived(resolved, result)


def run(name: "str | Scenario", fmu_dir: Path | str | None = None, progress: bool = False,
        outputs: list[str] | None = None, one_ode: bool = False, **overrides: Any) -> CosimResult:
    """Run scenario ``name`` with overrides (named parameters, ``stop_time``, ``step_size`` ...).

    ``name``: a scenario of ``scenarios/experiments``, the path of an experiment file (``.toml``), or a
    :class:`~scenarios.model.Scenario` (e.g. from :meth:`scenarios.circuit.Circuit.scenario`).

    Dotted keys (``controller.kp``) can be passed as ``**{"controller.kp": 1e-3}``.  ``outputs`` adds
    variables to record (``["cylinder.p_A", "valve.v_s"]``, or ``["all"]``: every output and driven input).
    ``one_ode``: integrate the circuit as one ODE instead (:func:`simulate_one_ode`; no FMU is loaded).
    Returns a :class:`~scenarios.master.CosimResult`; check ``result.error``.
    """
    if outputs:
        overrides = dict(overrides, outputs=list(outputs))
    resolved = resolve_scenario(name, overrides)
    if one_ode:
        return simulate_one_ode(resolved)
    bar = Progress(resolved.scenario.name) if progress else None
    return simulate(resolved, fmu_dir, bar)


def csv_text(result: CosimResult) -> str:
    """The signals as CSV text: ``time`` first, then ``instance.variable`` columns (SI)."""
    import io

    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(list(result.signals.dtype.names))
    for row in result.signals:
        w.writerow([f"{float(v):.10g}" for v in row])
    return buf.getvalue()


def csv_meta(result: CosimResult) -> dict:
    """What ``<stem>.meta.json`` holds: columns, units, error, timing and the run's settings."""
    names = list(result.signals.dtype.names)
    return dict(status=result.status, columns=names, units={n: result.units.get(n, "") for n in names},
                error=result.error, interrupted_at=result.failed_at if result.interrupted else None,
                failed_at=result.failed_at, failed_instance=result.failed_instance,
                wall_time_s=result.wall_time, **{k: v for k, v in result.meta.items()})


def _prepare_csv(result: CosimResult, path: Path) -> list[tuple[Path, Path]]:
    """The CSV and its meta in temporaries of their own: ``[(tmp, final), ...]`` for :func:`files.commit`."""
    meta = path.with_suffix(".meta.json")
    pairs = [(files.prepare(path, lambda t: t.write_text(csv_text(result))), path)]
    try:
        pairs.append((files.prepare(meta, lambda t: t.write_text(json.dumps(csv_meta(result), indent=2,
                                                                             default=float))), meta))
    except BaseException:
        files.discard(t for t, _ in pairs)
        raise
    return pairs


def write_csv(result: CosimResult, path: Path) -> None:
    """CSV with ``time`` first, then ``instance.variable`` columns (SI); units and ``status`` (ok, failed,
    interrupted) in ``<stem>.meta.json``.  Both are complete or, on a write error, the earlier pair is left."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    files.commit(_prepare_csv(result, path))


def plot(result: CosimResult, headline: list[str], path: Path, title: str = "", panel=None) -> None:
    """PNG of the headline signals, one panel each (display units: bar, mm).  ``panel``: a scenario's
    ``plot`` hook, ``panel(ax, column, result, scale)`` after each signal is drawn (:mod:`scenarios.hooks`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    files.write_with(path, lambda t: _save_figure(result, headline, t, title, panel))


def _save_figure(result: CosimResult, headline: list[str], path: Path, title: str = "", panel=None) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [h for h in headline if h in result.signals.dtype.names]
    fig, axes = plt.subplots(len(cols), 1, figsize=(8, 2.2 * len(cols) + 0.6), sharex=True, squeeze=False)
    t = result.time
    for ax, col in zip(axes[:, 0], cols):
        unit = result.units.get(col, "")
        disp, factor = DISPLAY.get(unit, (unit, 1.0))
        ax.plot(t, result[col] * factor, label=col)
        ax.set_ylabel(f"{col}\n[{disp}]" if disp else col)
        ax.grid(True, alpha=0.3)
        if panel is not None:
            panel(ax, col, result, factor)
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        import textwrap

        fig.suptitle(textwrap.fill(title, 100), fontsize=10)     # a long description wraps, not clipped
    if result.error:
        axes[0, 0].set_title(f"run failed: {result.error[:90]}", fontsize=8, color="red")
    elif result.interrupted:
        axes[0, 0].set_title(f"interrupted at t = {result.failed_at:.6g} s", fontsize=8, color="red")
    fig.tight_layout()
    fig.savefig(path, dpi=110, format="png")
    plt.close(fig)


def run_to_files(name: str, out: Path, overrides: dict[str, Any], fmu_dir: Path | None = None,
                 show_progress: bool = True, stop=None, one_ode: bool = False) -> CosimResult:
    """``run`` + CSV + meta + PNG into ``out``; a failed or interrupted run still writes what it computed
    (meta ``status``: ok, failed, interrupted) and an interrupted one then raises
    :class:`~scenarios.master.RunInterrupted`.

    The three files are written to temporaries and put in place together: a write error (a full disk)
    raises :class:`scenarios.files.WriteError` naming the file and leaves an earlier run's three files as
    they were, never a new CSV beside an old meta and plot.  ``one_ode``: the circuit as one ODE
    (:func:`simulate_one_ode`), the same three files."""
    resolved = resolve_scenario(name, overrides)
    name = resolved.scenario.name          # an experiment file given by its path: its stem
    hook(resolved.scenario, "plot")        # imported before the run, as the derived hook is
    if one_ode:
        result = simulate_one_ode(resolved)
        _write_set(result, resolved, Path(out), name)
        return result
    bar = Progress(name) if show_progress else None
    try:
        result = simulate(resolved, fmu_dir, bar, stop)
    except RunInterrupted as exc:
        if bar:
            bar.close()
        _write_set(exc.result, resolved, Path(out), name)
        raise
    if bar:
        bar.close()
    _write_set(result, resolved, Path(out), name)
    return result


def _write_set(result: CosimResult, resolved: ResolvedScenario, out: Path, name: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    pairs = _prepare_csv(result, out / f"{name}.csv")
    try:
        png = out / f"{name}.png"
        panel = hook(resolved.scenario, "plot")
        pairs.append((files.prepare(png, lambda t: _save_figure(result, resolved.experiment.headline, t,
                                                                resolved.scenario.description, panel)), png))
    except BaseException:
        files.discard(t for t, _ in pairs)
        raise
    files.commit(pairs)


__all__ = ["run", "simulate", "simulate_one_ode", "write_csv", "csv_text", "csv_meta", "plot", "run_to_files", "Progress",
           "ScenarioError", "RunInterrupted"]
