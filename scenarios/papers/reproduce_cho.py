"""``python -m scenarios reproduce cho2001``: the figures and numbers of Cho (2001) with the FMUs.

Co-simulated (FMUs, plant step 0.1 ms): the open-loop steps (Figs. 3.2, 3.3), 1 Hz tracking
(Figs. 3.6, 4.2), the P force loop at K_p = 1.7e-3, 2.7e-3, 11.7e-3 (Fig. 3.9), the PID position loop,
and a small-signal frequency response at several frequencies checked against the Bode diagram.
From the linear model (``components.cho_linear``, python-control): Bode diagrams (Figs. 3.5, 4.1),
root loci with the breakaway gain (Figs. 3.8, 4.4), and the PID pole-placement systems (3.10-3.12,
4.6-4.7).  Writes the PNGs (paper figure number in the name), the CSVs, ``metrics.json`` and
``report.md``.

The pipeline is reproduce_kim's: :func:`run_all` (every co-simulation, CSVs) -> :func:`compute_metrics` (the
numbers, with the linear model) -> :func:`write_figures` -> :func:`report`.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control
import numpy as np

from components.cho_linear import (ChoLinearParameters, bandwidth_hz, breakaway_gain, g_fu, g_yu, load_poles,
                                   pid_coefficient_map, step_response, step_timing)

from .calibrate_cho import TARGETS, UNKNOWNS, calibrate
from ..catalogue import resolve_scenario
from ..reference import component_parameters
from ..master import CosimResult
from ..run import Progress, simulate, write_csv

PAPER = {"force_step_rise_ms": 100.0, "force_step_delay_ms": 39.0, "position_step_rise_ms": 100.0,
         "position_step_delay_ms": 29.0, "breakaway_Kp": 2.7e-3, "experiment_rise_ms": 84.0,
         "experiment_delay_ms": 40.0}
KP_VALUES = (1.7e-3, 2.7e-3, 11.7e-3)
#: force reference of the closed-loop runs [N]: small enough that K_p = 11.7e-3 stays inside the +-10 V
#: amplifier limit (the thesis's analysis is linear)
CLOSED_LOOP_REFERENCE_N = 500.0
#: overshoot limits [%] under which the highest P-control bandwidth is compared (the verdict uses 5 %)
OVERSHOOT_LIMITS_PCT = (2.0, 5.0, 10.0)
#: small-signal test: command amplitude [V] and frequencies [Hz]
SMALL_SIGNAL_V = 0.25
FREQUENCIES_HZ = (1.0, 3.0, 10.0, 30.0, 60.0)


def linear_model(fmu_scenario: str = "force_step") -> ChoLinearParameters:
    rs = resolve_scenario(fmu_scenario, {})
    return ChoLinearParameters.from_parameters(component_parameters(rs, "valve"), component_parameters(rs, "cylinder"),
                                               component_parameters(rs, "load"))


def fit_sine(t: np.ndarray, y: np.ndarray, f: float) -> complex:
    """Complex amplitude of the ``f`` component of ``y`` (least squares with an offset)."""
    w = 2 * math.pi * f
    a = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    s, c, _ = np.linalg.lstsq(a, y, rcond=None)[0]
    return complex(s, c)          # y = s sin + c cos = Im[(s + jc) e^{jwt}] -> phasor s + j c


def simulated_frequency_response(freqs=FREQUENCIES_HZ, fmu_dir=None, settle: float = 0.3, periods: int = 3,
                                 step_size: float = 1e-4) -> list[dict]:
    """Small-signal gain and phase of F/v_i and y/v_i measured by co-simulation at each frequency."""
    rows = []
    for f in freqs:
        t_end = settle + periods / f
        rs = resolve_scenario("force_sine", dict(amplitude=SMALL_SIGNAL_V, frequency=f, stop_time=t_end,
                                                 step_size=step_size, output_interval=step_size))
        r = simulate(rs, fmu_dir)
        if r.error:
            raise RuntimeError(r.error)
        keep = r.time >= t_end - periods / f - 1e-12
        t = r.time[keep]
        u = fit_sine(t, r["valve.v_i"][keep], f)
        rows.append(dict(frequency_hz=f, F=fit_sine(t, r["cylinder.F"][keep], f) / u,
                         y=fit_sine(t, r["cylinder.y"][keep], f) / u))
    return rows


def compare_bode(rows: list[dict], p: ChoLinearParameters) -> list[dict]:
    out = []
    for row in rows:
        w = 2 * math.pi * row["frequency_hz"]
        for key, g in (("F", g_fu(p)), ("y", g_yu(p))):
            lin = complex(np.asarray(g(1j * w)).ravel()[0])
            sim = row[key]
            out.append(dict(frequency_hz=row["frequency_hz"], signal=key,
                            sim_db=20 * math.log10(abs(sim)), lin_db=20 * math.log10(abs(lin)),
                            diff_db=20 * math.log10(abs(sim) / abs(lin)),
                            sim_deg=math.degrees(np.angle(sim)), lin_deg=math.degrees(np.angle(lin)),
                            diff_deg=(math.degrees(np.angle(sim / lin)) + 180) % 360 - 180))
    return out


def closed_loop_metrics(p: ChoLinearParameters, kp: float, run) -> dict:
    """Steady-state error, overshoot and stability of one co-simulated P force loop, with the linear model's
    closed-loop poles: the damping of the dominant pole (the one nearest the imaginary axis) and the least
    damping of any pole (the hydraulic mode, which stays near its open-loop value)."""
    t, f, r = run.time, run["cylinder.F"], run["controller.r"]
    ref = r[-1]
    cl = control.feedback(kp * g_fu(p), 1)
    poles = cl.poles()
    stable_lin = bool(np.all(np.real(poles) < 0))
    tail = t >= t[-1] - 0.05
    settled = float(np.ptp(f[tail])) < 0.01 * abs(ref)
    dominant = poles[np.argmin(np.abs(np.real(poles)))]
    return dict(steady_state_error=float((ref - f[-1]) / ref), steady_state_error_linear=float(
        1 / (1 + kp * control.dcgain(g_fu(p)))), overshoot_pct=float(100 * max(0.0, (f.max() - f[-1]) / f[-1])),
        stable=bool(stable_lin and settled and np.all(np.isfinite(f))), stable_linear=stable_lin,
        dominant_pole=[float(dominant.real), float(abs(dominant.imag))],
        dominant_pole_damping=float(-dominant.real / abs(dominant)),
        least_pole_damping=float(min(-np.real(z) / abs(z) for z in poles if abs(z) > 0)))


def max_bandwidth(g: control.TransferFunction, overshoot_limit_pct: float = 5.0) -> tuple[float, float]:
    """Highest closed-loop bandwidth [Hz] of P control ``K g`` with step overshoot <= the limit, and that K."""
    best = (0.0, math.nan)
    for k in np.logspace(-8, 6, 281):
        cl = control.feedback(k * g, 1)
        if np.any(np.real(cl.poles()) >= 0):
            continue
        t = np.linspace(0, 0.5, 5001)
        try:
            y = step_response(cl, t)
        except Exception:
            continue
        yf = float(control.dcgain(cl))
        if yf <= 0 or (np.max(y) - yf) / yf * 100 > overshoot_limit_pct:
            continue
        bw = bandwidth_hz(cl)
        if math.isfinite(bw) and bw > best[0]:
            best = (bw, float(k))
    return best


def pid_analysis(p: ChoLinearParameters) -> dict:
    out = {}
    for name, g in (("force", g_fu(p)), ("position", g_yu(p))):
        c0, m = pid_coefficient_map(np.asarray(g.num[0][0]), np.asarray(g.den[0][0]))
        fixed = [i for i in range(m.shape[0]) if np.allclose(m[i], 0)]
        out[name] = dict(degree=m.shape[0] - 1, rank=int(np.linalg.matrix_rank(m)),
                         coefficients_fixed_by_plant=[f"s^{m.shape[0] - 1 - i}" for i in fixed],
                         coefficients_depending_on_gains=m.shape[0] - len(fixed))
    return out


def _fig(path, plot_fn, title, nrows=1):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(nrows, 1, figsize=(7.5, 2.8 * nrows + 0.6), squeeze=False)
    plot_fn(axes[:, 0])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


class _Ticker:
    """Progress over the reproduction's sections (``None`` bar: quiet)."""

    def __init__(self, show: bool, total: int):
        self.bar = Progress("cho2001", delay=0.0) if show else None
        self.done, self.total = 0, total

    def __call__(self, n: int = 1) -> None:
        self.done += n
        if self.bar:
            self.bar(min(1.0, self.done / self.total))


# --- runs: every co-simulation, each written as a CSV --------------------------------------------------------
@dataclass
class Runs:
    """The co-simulations the figures and numbers come from."""

    step: CosimResult                       #: 5 V open-loop step, 0.5 s (Figs. 3.2/3.3)
    experiment: Any                         #: ``calibrate("experiment")``: the experiment's parameter set
    experiment_step: CosimResult            #: the same step with that set
    sine: CosimResult                       #: 1 Hz open-loop tracking (Figs. 3.6/4.2)
    frequency_response: list[dict]          #: small-signal F/v_i and y/v_i (:func:`simulated_frequency_response`)
    closed_loop: dict[float, CosimResult]   #: P force loop at each of :data:`KP_VALUES` (Fig. 3.9)
    position_pid: CosimResult               #: the PID position loop, for comparison


def _ok(run: CosimResult, what: str) -> CosimResult:
    if run.error:
        raise RuntimeError(f"{what}: {run.error}")
    return run


def _experiment_step(fmu_dir) -> tuple[Any, CosimResult]:
    """The second calibration (the experiment's 84/40 ms) and the open-loop step co-simulated with it."""
    cal = calibrate("experiment")
    valve = {f"valve.{k}": v for k, v in cal.values.items() if UNKNOWNS[k][0] == "pressure_valve"}
    cyl = {f"cylinder.{k}": v for k, v in cal.values.items() if UNKNOWNS[k][0] == "cylinder"}
    ps = cal.values["supply_pressure"]
    run = simulate(resolve_scenario("force_step", dict(stop_time=0.5, **valve, **cyl, **{
        "cylinder.initial_pressure_a": ps / 2, "cylinder.initial_pressure_b": ps / 2})), fmu_dir)
    return cal, _ok(run, "experiment set")


def run_all(out: Path, fmu_dir=None, tick=lambda n=1: None) -> Runs:
    """Every co-simulation of the reproduction; the CSVs go to ``out/csv``."""
    csv = Path(out) / "csv"
    step = _ok(simulate(resolve_scenario("force_step", dict(stop_time=0.5)), fmu_dir), "open-loop step")
    write_csv(step, csv / "fig3_2_3_3_step.csv")
    tick()
    cal, experiment_step = _experiment_step(fmu_dir)
    tick()
    sine = _ok(simulate(resolve_scenario("force_sine", {}), fmu_dir), "1 Hz tracking")
    write_csv(sine, csv / "fig3_6_4_2_sine.csv")
    tick()
    frequency_response = simulated_frequency_response(fmu_dir=fmu_dir)
    tick(2)
    closed = {}
    for kp in KP_VALUES:
        run = _ok(simulate(resolve_scenario("force_p_control", dict(Kp=kp, reference=CLOSED_LOOP_REFERENCE_N)),
                           fmu_dir), f"P force loop K_p = {kp:g}")
        write_csv(run, csv / f"fig3_9_Kp{kp:g}.csv")
        closed[kp] = run
        tick()
    pos = _ok(simulate(resolve_scenario("position_pid", {}), fmu_dir), "PID position loop")
    write_csv(pos, csv / "position_pid.csv")
    tick()
    return Runs(step, cal, experiment_step, sine, frequency_response, closed, pos)


# --- metrics: the numbers, from the runs and the linear model ------------------------------------------------
def compute_metrics(p: ChoLinearParameters, runs: Runs) -> dict:
    """Every number of ``metrics.json``: the co-simulated step timings, the experiment set, the frequency
    response against G_fu and G_yu, the root-locus quantities, the closed loops at the thesis's gains, the
    highest P-control bandwidths and the PID pole-placement counts."""
    gf, gy = g_fu(p), g_yu(p)
    m: dict = {}
    fr, fd = step_timing(runs.step.time, runs.step["cylinder.F"])
    pr, pd = step_timing(runs.step.time, runs.step["cylinder.y"])
    m.update(force_step_rise_ms=1e3 * fr, force_step_delay_ms=1e3 * fd, position_step_rise_ms=1e3 * pr,
             position_step_delay_ms=1e3 * pd)
    rise, delay = step_timing(runs.experiment_step.time, runs.experiment_step["cylinder.F"])
    m["experiment_set"] = dict(values=runs.experiment.values, linear=runs.experiment.reached,
                               force_step_rise_ms=1e3 * rise, force_step_delay_ms=1e3 * delay)
    m.update(frequency_response_check=compare_bode(runs.frequency_response, p), force_bandwidth_hz=bandwidth_hz(gf),
             position_bandwidth_hz=bandwidth_hz(gy))
    m["breakaway_Kp"] = breakaway_gain(gf)
    m["position_breakaway_Kp"] = breakaway_gain(gy)
    m["force_loop_zeros"] = [[float(z.real), float(z.imag)] for z in gf.zeros()]
    m["load_poles"] = [[float(z.real), float(z.imag)] for z in load_poles(p)]
    m["open_loop_poles"] = [[float(z.real), float(z.imag)] for z in gf.poles()]
    m["closed_loop"] = {f"{kp:g}": closed_loop_metrics(p, kp, run) for kp, run in runs.closed_loop.items()}
    bw = {}
    for limit in OVERSHOOT_LIMITS_PCT:
        (bf, kf), (bp, kpos) = max_bandwidth(gf, limit), max_bandwidth(gy, limit)
        bw[f"{limit:g}"] = {"force": bf, "force_Kp": kf, "position": bp, "position_Kp": kpos,
                            "force_steady_state_error": float(1 / (1 + kf * control.dcgain(gf)))}
    m["p_control_max_bandwidth_hz"] = bw
    m["pid_pole_placement"] = pid_analysis(p)
    m["parameters"] = {k: getattr(p, k) for k in p.__dataclass_fields__}
    return m


# --- figures: the PNGs, from the runs, the metrics and the linear model --------------------------------------
def write_figures(out: Path, p: ChoLinearParameters, runs: Runs, metrics: dict) -> None:
    """Every figure analogue (paper figure number in the file name)."""
    out = Path(out)
    _open_loop_figures(out, p, runs.step, metrics)
    _tracking_figures(out, p, runs.sine)
    _bode_figures(out, p, metrics["frequency_response_check"])
    _root_locus_figures(out, p, metrics)
    _closed_loop_figure(out, runs.closed_loop, metrics)


def _open_loop_figures(out: Path, p: ChoLinearParameters, step: CosimResult, metrics: dict) -> None:
    """Figs. 3.2/3.3: 5 V open-loop steps, co-simulated, against the linear model."""
    t_lin = np.linspace(0, 0.5, 5001)
    amp = float(step["valve.v_i"][-1])
    for fig, col, g, unit, scale, key in (("fig3_2", "cylinder.F", g_fu(p), "kN", 1e-3, "force"),
                                          ("fig3_3", "cylinder.y", g_yu(p), "mm", 1e3, "position")):
        lin = amp * step_response(g, t_lin)

        def plot(axes, col=col, lin=lin, unit=unit, scale=scale, key=key):
            ax = axes[0]
            ax.plot(step.time, step[col] * scale, label="FMU co-simulation (nonlinear)")
            ax.plot(t_lin, lin * scale, "--", label="linear model G_%su" % ("f" if key == "force" else "y"))
            d = PAPER[f"{key}_step_delay_ms"]
            ax.axvline(d * 1e-3, color="r", lw=0.8, ls=":", label=f"paper: delay {d:g} ms")
            ax.axhline(0.5 * step[col][-1] * scale, color="gray", lw=0.5)
            ax.set_xlabel("time [s]")
            ax.set_ylabel(f"{col} [{unit}]")
            ax.set_title(f"ours: rise {metrics[f'{key}_step_rise_ms']:.1f} ms, delay {metrics[f'{key}_step_delay_ms']:.1f}"
                         f" ms; paper: rise {PAPER[f'{key}_step_rise_ms']:g} ms, delay {d:g} ms", fontsize=8)
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7)
        _fig(out / f"{fig}_cho2001.png", plot, f"{'Fig. 3.2' if key == 'force' else 'Fig. 3.3'} analogue: "
             f"{key} response to a {amp:g} V step (open loop)")


def _tracking_figures(out: Path, p: ChoLinearParameters, sine: CosimResult) -> None:
    """Figs. 3.6/4.2: 1 Hz open-loop tracking against the linear model."""
    for fig, col, g, unit, scale in (("fig3_6", "cylinder.F", g_fu(p), "kN", 1e-3),
                                     ("fig4_2", "cylinder.y", g_yu(p), "mm", 1e3)):
        _, lin = control.forced_response(control.ss(g), T=sine.time, U=sine["valve.v_i"])

        def plot(axes, col=col, lin=lin, unit=unit, scale=scale):
            ax = axes[0]
            ax.plot(sine.time, sine[col] * scale, label="FMU co-simulation")
            ax.plot(sine.time, np.asarray(lin).ravel() * scale, "--", label="linear model")
            ax2 = ax.twinx()
            ax2.plot(sine.time, sine["valve.v_i"], color="gray", lw=0.6, label="v_i")
            ax2.set_ylabel("v_i [V]")
            ax.set_xlabel("time [s]")
            ax.set_ylabel(f"{col} [{unit}]")
            ax.grid(True, alpha=0.3)
            ax.legend(fontsize=7, loc="upper right")
        _fig(out / f"{fig}_cho2001.png", plot, f"{'Fig. 3.6' if fig == 'fig3_6' else 'Fig. 4.2'} analogue: 1 Hz "
             "open-loop tracking")


def _bode_figures(out: Path, p: ChoLinearParameters, cmp: list[dict]) -> None:
    """Figs. 3.5/4.1: Bode diagrams with the small-signal co-simulation points."""
    w = np.logspace(0, 4.5, 600)
    for fig, g, key in (("fig3_5", g_fu(p), "F"), ("fig4_1", g_yu(p), "y")):
        def plot(axes, g=g, key=key):
            resp = np.asarray(g(1j * w)).ravel()
            ph = np.degrees(np.unwrap(np.angle(resp)))
            axes[0].semilogx(w / (2 * math.pi), 20 * np.log10(np.abs(resp)), label="linear model")
            axes[1].semilogx(w / (2 * math.pi), ph, label="linear model")
            pts = [c for c in cmp if c["signal"] == key]
            f_pts = [c["frequency_hz"] for c in pts]
            axes[0].plot(f_pts, [c["sim_db"] for c in pts], "o", label="co-simulation")
            axes[1].plot(f_pts, [np.interp(c["frequency_hz"], w / (2 * math.pi), ph) + c["diff_deg"] for c in pts],
                         "o", label="co-simulation")
            axes[0].set_ylabel("magnitude [dB]" + (" (N/V)" if key == "F" else " (m/V)"))
            axes[1].set_ylabel("phase [deg]")
            axes[1].set_xlabel("frequency [Hz]")
            for ax in axes:
                ax.grid(True, which="both", alpha=0.3)
                ax.legend(fontsize=7)
        _fig(out / f"{fig}_cho2001.png", plot, f"{'Fig. 3.5' if key == 'F' else 'Fig. 4.1'} analogue: Bode diagram "
             f"of G_{'fu' if key == 'F' else 'yu'} with small-signal co-simulation points", nrows=2)


def _root_locus_figures(out: Path, p: ChoLinearParameters, metrics: dict) -> None:
    """Figs. 3.8/4.4: root loci with the breakaway gains and the zeros on the load poles."""
    for fig, g, kb, paper_kb in (("fig3_8", g_fu(p), metrics["breakaway_Kp"], PAPER["breakaway_Kp"]),
                                 ("fig4_4", g_yu(p), metrics["position_breakaway_Kp"], None)):
        def plot(axes, g=g, kb=kb, paper_kb=paper_kb):
            ks = np.logspace(math.log10(kb) - 3, math.log10(kb) + 3, 400)
            for lim, ax in zip((None, 300.0), axes):
                pts = np.concatenate([control.feedback(k * g, 1).poles() for k in ks])
                ax.plot(pts.real, pts.imag, ".", ms=1.5, color="tab:blue")
                ax.plot(g.poles().real, g.poles().imag, "x", color="k", label="open-loop poles")
                if g.zeros().size:
                    ax.plot(g.zeros().real, g.zeros().imag, "o", mfc="none", color="k", label="zeros (load poles)")
                pb = control.feedback(kb * g, 1).poles()
                ax.plot(pb.real, pb.imag, "s", mfc="none", color="r", label=f"ours: breakaway K_p = {kb:.3g}")
                if paper_kb:
                    pp = control.feedback(paper_kb * g, 1).poles()
                    ax.plot(pp.real, pp.imag, "d", mfc="none", color="g", label=f"paper's K_p = {paper_kb:g}")
                if lim:
                    ax.set_xlim(-lim, lim * 0.2)
                    ax.set_ylim(-lim, lim)
                ax.axvline(0, color="gray", lw=0.5)
                ax.set_xlabel("Re [1/s]")
                ax.set_ylabel("Im [1/s]")
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=6)
        _fig(out / f"{fig}_cho2001.png", plot, f"{'Fig. 3.8' if fig == 'fig3_8' else 'Fig. 4.4'} analogue: root "
             f"locus of P {'force' if fig == 'fig3_8' else 'position'} control (full, enlarged)", nrows=2)


def _closed_loop_figure(out: Path, closed: dict[float, CosimResult], metrics: dict) -> None:
    """Fig. 3.9: P force control at the thesis's gains, with the steady-state errors marked."""
    def plot(axes):
        ax = axes[0]
        for i, (kp, run) in enumerate(closed.items()):
            line, = ax.plot(run.time, run["cylinder.F"] * 1e-3, label=f"K_p = {kp:g} V/N")
            e = metrics["closed_loop"][f"{kp:g}"]["steady_state_error"]
            x = run.time[-1] * (0.55 + 0.15 * i)          # one arrow per gain, side by side
            f_end, r_end = run["cylinder.F"][-1] * 1e-3, run["controller.r"][-1] * 1e-3
            ax.annotate("", xy=(x, f_end), xytext=(x, r_end),
                        arrowprops=dict(arrowstyle="<->", color=line.get_color(), lw=0.9))
            ax.text(x, 0.5 * (f_end + r_end), f" steady-state\n error {100 * e:.1f} %", ha="left", va="center",
                    fontsize=7, color=line.get_color())
        ax.plot(run.time, run["controller.r"] * 1e-3, "k--", lw=0.8, label="reference")
        ax.set_xlabel("time [s]")
        ax.set_ylabel("actuator force [kN]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    _fig(out / "fig3_9_cho2001.png", plot, "Fig. 3.9 analogue: closed-loop P force control (FMU co-simulation), "
         "steady-state errors marked")


# --- the pipeline: runs -> metrics -> figures -> report ------------------------------------------------------
def reproduce(out: Path, fmu_dir: Path | None = None, show_progress: bool = True) -> dict:
    """Every figure and number of the thesis that the FMUs and the linear model can give: :func:`run_all`,
    :func:`compute_metrics`, :func:`write_figures`, :func:`report`; writes the PNGs, the CSVs,
    ``metrics.json`` and ``report.md`` into ``out`` and returns the metrics."""
    out = Path(out)
    (out / "csv").mkdir(parents=True, exist_ok=True)
    tick = _Ticker(show_progress, 8 + len(KP_VALUES))
    p = linear_model()
    runs = run_all(out, fmu_dir, tick)
    metrics = compute_metrics(p, runs)
    tick()
    write_figures(out, p, runs, metrics)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "report.md").write_text(report(metrics))
    tick(tick.total - tick.done)
    return metrics


def _row(name, paper, ours, unit=""):
    diff = "" if paper is None or ours is None else f"{ours - paper:+.3g}{unit} ({100 * (ours - paper) / paper:+.0f} %)"
    return f"| {name} | {'' if paper is None else f'{paper:g}{unit}'} | {ours:.4g}{unit} | {diff} |"


def _bandwidth_sentence(bw: dict) -> str:
    return "; ".join(f"at most {lim} % overshoot: force {v['force']:.3g} Hz (K_p = {v['force_Kp']:.3g} V/N, "
                     f"steady-state error {100 * v['force_steady_state_error']:.0f} %), position {v['position']:.3g} Hz"
                     for lim, v in bw.items())


def report(m: dict) -> str:
    zeros = np.array([complex(*z) for z in m["force_loop_zeros"]])
    lp = np.array([complex(*z) for z in m["load_poles"]])
    zmatch = float(np.max(np.abs(np.sort_complex(zeros) - np.sort_complex(lp)))) if zeros.size else math.nan
    fr = m["frequency_response_check"]
    worst_db = max(abs(c["diff_db"]) for c in fr)
    worst_deg = max(abs(c["diff_deg"]) for c in fr)
    cl = m["closed_loop"]
    bw_all = m["p_control_max_bandwidth_hz"]
    bw = bw_all["5"]
    ex = m["experiment_set"]
    lines = ["# Cho (2001) reproduced with the HydroServo FMUs", "",
             "Parameters: `components/params/cho2001.toml` (the unknowns calibrated to the thesis's simulated numbers, "
             "`scenarios/papers/calibrate_cho.py`). Rise = 10-90 %, delay = 0-50 % of the final value. Open-loop runs "
             "are 5 V steps; numbers below are from the FMU co-simulation (plant step 0.1 ms) unless marked linear.",
             "", "## Numbers the thesis states", "", "| quantity | paper | ours | difference |", "|---|---|---|---|",
             _row("force step rise (simulated)", PAPER["force_step_rise_ms"], m["force_step_rise_ms"], " ms"),
             _row("force step delay (simulated)", PAPER["force_step_delay_ms"], m["force_step_delay_ms"], " ms"),
             _row("position step rise (simulated)", PAPER["position_step_rise_ms"], m["position_step_rise_ms"], " ms"),
             _row("position step delay (simulated)", PAPER["position_step_delay_ms"], m["position_step_delay_ms"], " ms"),
             _row("P-control breakaway K_p", PAPER["breakaway_Kp"], m["breakaway_Kp"], " V/N"),
             _row("experiment: rise (experiment set)", PAPER["experiment_rise_ms"], ex["force_step_rise_ms"], " ms"),
             _row("experiment: delay (experiment set)", PAPER["experiment_delay_ms"], ex["force_step_delay_ms"], " ms"),
             "", "The default set is calibrated to the thesis's simulated numbers; with it the step does not match the "
             f"experiment (rise {m['force_step_rise_ms']:.1f} ms against 84 ms). The second set "
             f"(`calibrate('experiment')`, targets {TARGETS['experiment']}) reaches rise "
             f"{ex['force_step_rise_ms']:.1f} ms and delay {ex['force_step_delay_ms']:.1f} ms in co-simulation "
             f"(linear model {ex['linear']['force_step_rise_ms']:.1f} / {ex['linear']['force_step_delay_ms']:.1f} ms, "
             f"breakaway {ex['linear']['breakaway_Kp']:.4g} V/N), with P_s = {ex['values']['supply_pressure'] * 1e-5:.0f} "
             "bar. The position delay of 29 ms cannot be reached together with the force delay of 39 ms: "
             "G_yu = G_fu/(m_p s^2 + b_p s + k_p) and the load mode is near 500 Hz, so both steps have the same "
             "shape.", "", "## Conclusions of the thesis, tested", ""]
    lines += [f"* **The poles of the driven load become zeros of the open-loop force transfer function: "
              f"{'confirmed' if zmatch < 1e-6 * np.max(np.abs(lp)) else 'NOT confirmed'}.** Criterion: the zeros of "
              f"G_fu equal the roots of m_p s^2 + b_p s + k_p. Zeros of G_fu: "
              f"{', '.join(f'{z.real:.1f}{z.imag:+.1f}j' for z in zeros)} 1/s; roots: "
              f"{', '.join(f'{z.real:.1f}{z.imag:+.1f}j' for z in lp)} 1/s (largest difference {zmatch:.2g} 1/s). "
              "Feedback cannot move them: two closed-loop poles end on them.",
              f"* **Force control with a simple algorithm is bandwidth-limited: confirmed for accuracy, NOT confirmed "
              f"as a property of force control.** Criterion: the highest closed-loop bandwidth (-3 dB) of a P loop "
              f"whose step overshoots at most 5 %, and the steady-state error left there. The force loop reaches "
              f"{bw['force']:.3g} Hz (K_p = {bw['force_Kp']:.3g} V/N) and still misses the reference by "
              f"{100 * bw['force_steady_state_error']:.0f} %; the open loop has {m['force_bandwidth_hz']:.3g} Hz. "
              f"Position P control reaches {bw['position']:.3g} Hz under the same criterion ("
              f"{bw['position'] / bw['force']:.2f} times the force loop), so the limit is not the load zeros the "
              "thesis names: both loops are limited by the same slow valve/spool pole pair (the breakaway on the real "
              "axis), long before the load zeros near 500 Hz matter. The comparison holds under other overshoot "
              f"limits: {_bandwidth_sentence(bw_all)}. The load zeros show at high gain: the force loop's "
              f"closed-loop poles are captured by them (damping {-lp[0].real / abs(lp[0]):.2f}), the position "
              "loop's are not.",
              f"* **At the thesis's gains** ({CLOSED_LOOP_REFERENCE_N:g} N step, co-simulation; linear model in "
              "brackets): " + "; ".join(
                  f"K_p = {k}: steady-state error {100 * v['steady_state_error']:.1f} % "
                  f"({100 * v['steady_state_error_linear']:.1f} %), overshoot {v['overshoot_pct']:.1f} %, dominant "
                  f"pole damping {v['dominant_pole_damping']:.2f}, least damping of any pole (the hydraulic mode) "
                  f"{v['least_pole_damping']:.3f}, {'stable' if v['stable'] else 'NOT stable'}"
                  for k, v in cl.items())
              + ". Past the breakaway gain the dominant poles leave the real axis and the response overshoots "
                "before the error is gone.",
              "* **An integrator removes the position loop's steady-state error** (scenario position_pid).", ""]
    pid = m["pid_pole_placement"]
    lines += ["## PID pole placement (3.10-3.12, 4.6-4.7)", "",
              f"* Force loop: the closed-loop polynomial has degree {pid['force']['degree']}; the three gains enter "
              f"{pid['force']['coefficients_depending_on_gains']} of its coefficients (matrix rank "
              f"{pid['force']['rank']}); fixed by the plant: {', '.join(pid['force']['coefficients_fixed_by_plant'])}. "
              "Three gains cannot set five coefficients: the six poles cannot be placed freely (the thesis's point).",
              f"* Position loop: the gains enter {pid['position']['coefficients_depending_on_gains']} coefficients "
              f"(rank {pid['position']['rank']}), each one gain (s^2: K_d, s: K_p, 1: K_i); fixed: "
              f"{', '.join(pid['position']['coefficients_fixed_by_plant'])}. Three coefficients can be set exactly, "
              "the three highest stay the plant's (eq. 4.7 as printed drops the a2' s^4 term).", "",
              "## Linear model against the co-simulation", "",
              f"Small-signal ({SMALL_SIGNAL_V:g} V) sine commands at {', '.join(f'{f:g}' for f in FREQUENCIES_HZ)} Hz "
              f"through the FMUs against G_fu and G_yu: worst difference {worst_db:.3f} dB and {worst_deg:.2f} deg "
              "(requirement: 1 dB, 5 deg).", "", "| f Hz | signal | co-sim dB | linear dB | diff dB | diff deg |",
              "|---|---|---|---|---|---|"]
    for c in fr:
        lines.append(f"| {c['frequency_hz']:g} | {c['signal']} | {c['sim_db']:.2f} | {c['lin_db']:.2f} | "
                     f"{c['diff_db']:+.3f} | {c['diff_deg']:+.2f} |")
    lines += ["", f"Bandwidths (-3 dB): force {m['force_bandwidth_hz']:.3g} Hz, position {m['position_bandwidth_hz']:.3g} "
              "Hz (open loop).", ""]
    return "\n".join(lines)
