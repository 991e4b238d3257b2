"""Python API: run a scenario, write its CSV, metadata and plot.

>>> from scenarios import run
>>> result = run("force_step", Kp=2.7e-3)          # doctest: +SKIP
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
from .master import CosimResult, Master
from .model import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_FMU_DIR = ROOT / "fmus"

#: display conversion for plots and reports only (the data stay SI)
DISPLAY = {"Pa": ("bar", 1e-5), "m": ("mm", 1e3), "m/s": ("mm/s", 1e3), "m3/s": ("L/min", 6e4)}


class Progress:
    """A text progress bar on stderr that appears only once a run has taken more than a second."""

    def __init__(self, label: str, stream=None, delay: float = 1.0):
        self.label, self.stream, self.delay = label, stream or sys.stderr, delay
        self.t0 = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        elapsed = time.perf_counter() - self.t0
        if elapsed < self.delay and fraction < 1.0:
            return
        if not self.shown and fraction >= 1.0 and elapsed < self.delay:
            return
        self.shown = True
        width = 30
        filled = int(round(width * fraction))
        eta = elapsed / fraction * (1.0 - fraction) if fraction > 0 else math.inf
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f}% "
                          f"eta {eta:5.1f} s")
        if fraction >= 1.0:
            self.stream.write("\n")
        self.stream.flush()


def itae_response(t: np.ndarray, reference: float, omega: float) -> np.ndarray:
    """Step response of the 3rd-order ITAE prototype (Kim & Chang eq. 37) to ``reference``."""
    import control

    g = control.tf([omega ** 3], [1.0, 1.75 * omega, 2.15 * omega ** 2, omega ** 3])
    _, y = control.step_response(g, T=t - t[0])
    return reference * np.asarray(y)


def _add_derived(resolved: ResolvedScenario, result: CosimResult) -> CosimResult:
    """Columns that are not FMU outputs, for the velocity loop: the ideal responses.

    ``itae.omega``: the continuous ITAE prototype (Kim & Chang eq. 37) for the reference step;
    ``ideal.omega``: the sampled design on its own model (:func:`components.kim_controller.ideal_response`).
    """
    if resolved.scenario.reference != "kim" or "reference" not in resolved.values or result.signals.size < 2:
        return result
    from components.kim_controller import StateFeedback, ideal_response

    from .reference import component_parameters
    params = component_parameters(resolved, "controller")
    sig = result.signals
    names = list(sig.dtype.names) + ["itae.omega", "ideal.omega"]
    out = np.zeros(sig.shape, dtype=[(n, "f8") for n in names])
    for n in sig.dtype.names:
        out[n] = sig[n]
    if sig.size:
        r = resolved.values["reference"]
        out["itae.omega"] = itae_response(sig["time"], r, params.omega_c)
        out["ideal.omega"] = ideal_response(StateFeedback(params), r, sig["time"])
    result.signals = out
    result.units.update({"itae.omega": "rad/s", "ideal.omega": "rad/s"})
    return result


def simulate(resolved: ResolvedScenario, fmu_dir: Path | None = None, progress=None) -> CosimResult:
    """Co-simulate a resolved scenario with the FMUs in ``fmu_dir`` (default ``fmus/``)."""
    master = Master(resolved.system, resolved.experiment, Path(fmu_dir or DEFAULT_FMU_DIR), resolved.coupling)
    result = master.run(progress=progress)
    result.meta.update(scenario=resolved.scenario.name, settings=resolved.values)
    return _add_derived(resolved, result)


def run(name: str, fmu_dir: Path | str | None = None, progress: bool = False, outputs: list[str] | None = None,
        **overrides: Any) -> CosimResult:
    """Run scenario ``name`` with overrides (named parameters, ``stop_time``, ``step_size`` ...).

    Dotted keys (``controller.kp``) can be passed as ``**{"controller.kp": 1e-3}``.  ``outputs`` adds
    variables to record (``["cylinder.p_A", "valve.v_s"]``, or ``["all"]``: every output and driven input).
    Returns a :class:`~scenarios.master.CosimResult`; check ``result.error``.
    """
    if outputs:
        overrides = dict(overrides, outputs=list(outputs))
    resolved = resolve_scenario(name, overrides)
    bar = Progress(name) if progress else None
    return simulate(resolved, fmu_dir, bar)


def write_csv(result: CosimResult, path: Path) -> None:
    """CSV with ``time`` first, then ``instance.variable`` columns (SI); units in ``<stem>.meta.json``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    names = list(result.signals.dtype.names)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in result.signals:
            w.writerow([f"{float(v):.10g}" for v in row])
    meta = dict(columns=names, units={n: result.units.get(n, "") for n in names}, error=result.error,
                failed_at=result.failed_at, failed_instance=result.failed_instance,
                wall_time_s=result.wall_time, **{k: v for k, v in result.meta.items()})
    path.with_suffix(".meta.json").write_text(json.dumps(meta, indent=2, default=float))


def plot(result: CosimResult, headline: list[str], path: Path, title: str = "") -> None:
    """PNG of the headline signals, one panel each (display units: bar, mm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = [h for h in headline if h in result.signals.dtype.names]
    extra = [c for c in ("itae.omega", "ideal.omega") if c in result.signals.dtype.names]
    fig, axes = plt.subplots(len(cols), 1, figsize=(8, 2.2 * len(cols) + 0.6), sharex=True, squeeze=False)
    t = result.time
    for ax, col in zip(axes[:, 0], cols):
        unit = result.units.get(col, "")
        disp, factor = DISPLAY.get(unit, (unit, 1.0))
        ax.plot(t, result[col] * factor, label=col)
        if col == "motor.omega":
            for e in extra:
                ax.plot(t, result[e], "--", lw=0.9, label={"itae.omega": "ITAE (continuous)",
                                                            "ideal.omega": "design on exact model"}[e])
        ax.set_ylabel(f"{col}\n[{disp}]" if disp else col)
        ax.grid(True, alpha=0.3)
        if col == "motor.omega" and extra:
            ax.legend(loc="lower right")
    axes[-1, 0].set_xlabel("time [s]")
    if title:
        fig.suptitle(title, fontsize=10)
    if result.error:
        axes[0, 0].set_title(f"run failed: {result.error[:90]}", fontsize=8, color="red")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def run_to_files(name: str, out: Path, overrides: dict[str, Any], fmu_dir: Path | None = None,
                 show_progress: bool = True) -> CosimResult:
    """``run`` + CSV + meta + PNG into ``out``; a failed run still writes what it computed."""
    resolved = resolve_scenario(name, overrides)
    result = simulate(resolved, fmu_dir, Progress(name) if show_progress else None)
    out = Path(out)
    write_csv(result, out / f"{name}.csv")
    plot(result, resolved.experiment.headline, out / f"{name}.png", resolved.scenario.description)
    return result


__all__ = ["run", "simulate", "write_csv", "plot", "run_to_files", "ScenarioError"]
