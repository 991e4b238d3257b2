"""``python -m scenarios reproduce kim1992``: the analogues of Kim & Chang (1992) Figs. 7-14.

Every run is the ``velocity_step`` scenario co-simulated with the FMUs (plant exchange 0.1 ms, controller
5 ms).  Writes the figures (paper figure number in the file name, the ideal ITAE response in each), one CSV
per run, ``metrics.json`` and ``report.md`` testing the paper's three conclusions with numbers.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..catalogue import resolve_scenario
from ..run import Progress, simulate, write_csv

CONTROLLERS = {"taylor": "Model #1 (Taylor)", "taylor_integral": "Model #1 + integrator",
               "feedback_linearization": "Model #2 (feedback linearisation)"}
STOP = 2.0


#: how a run whose load acts from t = 0 starts (``reproduce(loaded_start=...)``, ``--loaded-start``):
#: ``"equilibrium"`` -- at standstill with the load held (P_L = T_L/D_m, the spool feeding the leakage), the
#: default, since the paper's Fig. 13 (c) has Model #2 "almost coinciding with ITAE as without load";
#: ``"zero"`` -- from the zero state, so the load first turns the motor backwards.
LOADED_STARTS = ("equilibrium", "zero")


def loaded_equilibrium(load_torque: float) -> dict[str, float]:
    """Standstill under ``load_torque`` [N.m]: ``motor.initial_pressure_a``, ``motor.initial_pressure_b`` [Pa],
    ``servovalve.initial_spool`` [A].

    At omega = 0 the friction vanishes, so eq. (4) gives D_m P_L = T_L; eq. (6) with omega = 0 asks the
    valve for the leakage flow alone, Q(x_v, P_L) = (C_0) P_L^n, solved for x_v with eq. (2).  The chambers
    start on the symmetric case ``p_A + p_B = P_s + P_T`` (``p_A, p_B = (P_s + P_T +- P_L)/2``), where
    ``Q_A = -Q_B = Q_L`` of eq. (2): both chamber equations are then at rest too.
    """
    from scipy.optimize import brentq

    from components.gear_motor import GearMotor, default_parameters as motor_defaults
    from components.servovalve import Servovalve, default_parameters as valve_defaults

    motor, valve = GearMotor(motor_defaults()), Servovalve(valve_defaults())
    p_l = load_torque / motor.dm
    leak = motor.leakage(0.0, p_l)[0]
    spool = brentq(lambda x: valve.flow(x, p_l)[0] - leak, -1.0, 1.0, xtol=1e-15) if leak else 0.0
    mean = 0.5 * (valve.ps + valve.pt)
    return {"motor.initial_pressure_a": mean + 0.5 * p_l, "motor.initial_pressure_b": mean - 0.5 * p_l,
            "servovalve.initial_spool": spool}


@dataclass
class Run:
    key: str
    figure: str
    controller: str
    reference: float
    load_torque: float = 0.0
    load_on: float = 1.0
    load_off: float = 1.5
    extra: dict = field(default_factory=dict)
    loaded_start: str = "equilibrium"

    def overrides(self) -> dict:
        start = {}
        if self.load_torque and self.load_on <= 0.0 and self.loaded_start == "equilibrium":
            start = loaded_equilibrium(self.load_torque)
        return dict(controller=self.controller, reference=self.reference, load_torque=self.load_torque,
                    load_on=self.load_on, load_off=self.load_off, stop_time=STOP, **start, **self.extra)


def runs(loaded_start: str = "equilibrium") -> list[Run]:
    if loaded_start not in LOADED_STARTS:
        raise ValueError(f"loaded_start = {loaded_start!r} is not one of {', '.join(LOADED_STARTS)}")
    other = LOADED_STARTS[1 - LOADED_STARTS.index(loaded_start)]
    out = []
    for fig, ctrl in (("fig07", "taylor"), ("fig09", "taylor_integral"), ("fig11", "feedback_linearization")):
        for r in (10.0, 30.0, 50.0):
            out.append(Run(f"{fig}_{ctrl}_R{r:g}", fig, ctrl, r))
    for fig, ctrl in (("fig08", "taylor"), ("fig10", "taylor_integral"), ("fig12", "feedback_linearization")):
        for tl in (5.0, 10.0):
            out.append(Run(f"{fig}_{ctrl}_R20_TL{tl:g}", fig, ctrl, 20.0, tl))
    for ctrl in ("feedback_linearization", "taylor_integral"):
        for tl in (0.0, 5.0):         # Fig. 13: load from t = 0 on
            out.append(Run(f"fig13_{ctrl}_R150_TL{tl:g}", "fig13", ctrl, 150.0, tl, 0.0, 10 * STOP,
                           loaded_start=loaded_start))
        for tl in (5.0, 10.0):        # Fig. 14: load applied at 1 s (and kept)
            out.append(Run(f"fig14_{ctrl}_R150_TL{tl:g}", "fig14", ctrl, 150.0, tl, 1.0, 10 * STOP))
    # Model #1 without integrator far from its linearisation point (conclusion a)
    out.append(Run("extra_taylor_R150", "extra", "taylor", 150.0))
    # the other loaded start of Fig. 13 (c), for comparison
    for ctrl in ("feedback_linearization", "taylor_integral"):
        out.append(Run(f"extra_{other}_start_{ctrl}_R150_TL5", "extra", ctrl, 150.0, 5.0, 0.0, 10 * STOP,
                       loaded_start=other))
    # the D/A limit of the experiment (+-5 V), absent from the paper's extended simulations
    out.append(Run("extra_saturation_feedback_linearization_R50", "extra", "feedback_linearization", 50.0,
                   extra={"controller.saturation": 5.0}))
    return out


#: the window before the load is removed over which "the error while the load is on" is averaged [s]
LOADED_WINDOW_S = 0.1
#: recovery band after a load step: back within this share of R
RECOVERY_BAND = 0.02


def rise_time_ms(t: np.ndarray, w: np.ndarray, r: float) -> float | None:
    """10-90 % rise time [ms] of ``w`` towards ``r``: first crossings, ``None`` if 90 % is never reached."""
    if not np.any(w >= 0.9 * r):
        return None
    return float(1e3 * (t[np.argmax(w >= 0.9 * r)] - t[np.argmax(w >= 0.1 * r)]))


def load_metrics(t: np.ndarray, w: np.ndarray, run: Run) -> dict:
    """Load dip, recovery time and the error while the load is on, for a load applied inside the run."""
    r = run.reference
    if not (run.load_torque and 0 < run.load_on < t[-1]):
        window = (t >= t[-1] - LOADED_WINDOW_S) if run.load_torque else np.zeros_like(t, bool)
        return dict(load_dip=None, recovery_s=None,
                    error_while_loaded=float(np.mean(r - w[window])) if window.any() else None)
    end = min(run.load_off, t[-1])
    win = (t >= run.load_on) & (t < end)
    tw, ww = t[win], w[win]
    bad = np.abs(ww - r) > RECOVERY_BAND * r
    if not bad.any():
        recovery = 0.0
    elif bad[-1]:
        recovery = None             # not back within the band before the load is removed
    else:
        recovery = float(tw[np.nonzero(bad)[0][-1] + 1] - run.load_on)
    loaded = win & (t >= end - LOADED_WINDOW_S)
    return dict(load_dip=float(r - np.min(w[(t >= run.load_on) & (t < end + 1e-9)])), recovery_s=recovery,
                error_while_loaded=float(np.mean(r - w[loaded])))


def step_metrics(t: np.ndarray, w: np.ndarray, itae: np.ndarray, run: Run, ideal: np.ndarray) -> dict:
    """Step-response measures of one run: errors are ``R - omega`` [rad/s]; ``_pct`` is a share of R."""
    r = run.reference
    i90 = min(np.searchsorted(t, 0.9), len(w) - 1)
    before = t < (run.load_on if run.load_torque and run.load_on > 0 else t[-1] + 1)
    m = dict(rise_ms=rise_time_ms(t, w, r), ideal_rise_ms=rise_time_ms(t, ideal, r),
             overshoot_pct=float(100 * max(0.0, (np.max(w[before]) - r) / r)), min_speed=float(np.min(w)),
             ss_error_0p9s=float(r - w[i90]), ss_error_end=float(r - w[-1]),
             max_dev_from_itae=float(np.max(np.abs(w[:i90] - itae[:i90]))),
             max_dev_from_ideal=float(np.max(np.abs(w[:i90] - ideal[:i90]))))
    m["max_dev_from_itae_pct"] = 100 * m["max_dev_from_itae"] / r
    m["max_dev_from_ideal_pct"] = 100 * m["max_dev_from_ideal"] / r
    m.update(load_metrics(t, w, run))
    return m


def figure(path: Path, title: str, items: list[tuple]) -> None:
    """One panel per run: speed, the ITAE prototype, the design's ideal response and, for loaded runs, the
    load torque on a second axis (the paper's Fig. 8 draws the load device's torque)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(items)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.3 * n + 0.6), sharex=True, squeeze=False)
    for ax, (label, t, w, itae, ideal, torque) in zip(axes[:, 0], items):
        ax.plot(t, w, label=label)
        ax.plot(t, itae, "k--", lw=0.9, label="ITAE prototype (w = 50 rad/s)")
        ax.plot(t, ideal, ":", color="tab:red", lw=1.0, label="same design on its exact model")
        ax.set_ylabel("speed [rad/s]")
        ax.grid(True, alpha=0.3)
        loaded = bool(np.any(torque))
        ax.legend(fontsize=7, loc="lower center" if loaded else "lower right")
        if loaded:
            ax2 = ax.twinx()
            ax2.plot(t, torque, color="tab:gray", lw=1.0, ls="-.", label="load torque T_L (right axis)")
            ax2.set_ylabel("T_L [N.m]", color="tab:gray")
            ax2.set_ylim(0, 3.0 * np.max(torque))      # the torque trace a third of the way up
            ax2.legend(fontsize=7, loc="upper center")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


FIG_TITLES = {
    "fig07": "Fig. 7 analogue: Model #1 state feedback, steps 10/30/50 rad/s, no load",
    "fig08": "Fig. 8 analogue: Model #1, 20 rad/s, 5 and 10 N.m from 1 s to 1.5 s",
    "fig09": "Fig. 9 analogue: Model #1 with integrator, steps 10/30/50 rad/s",
    "fig10": "Fig. 10 analogue: Model #1 with integrator, 20 rad/s, 5 and 10 N.m from 1 s to 1.5 s",
    "fig11": "Fig. 11 analogue: Model #2 (feedback linearisation), steps 10/30/50 rad/s",
    "fig12": "Fig. 12 analogue: Model #2, 20 rad/s, 5 and 10 N.m from 1 s to 1.5 s",
    "fig13": "Fig. 13 analogue: 150 rad/s, 0 and 5 N.m from t = 0: Model #2 vs Model #1 + integrator",
    "fig14": "Fig. 14 analogue: 150 rad/s, 5 and 10 N.m from 1 s: Model #2 vs Model #1 + integrator",
    "extra": "Extra: Model #1 at 150 rad/s, the other loaded start, the experiment's +-5 V D/A limit",
}


def simulate_run(run: Run, fmu_dir: Path | None, csv_dir: Path) -> tuple[dict, tuple]:
    """Co-simulate one run, write its CSV, return its metrics and its curves for the figures."""
    res = simulate(resolve_scenario("velocity_step", run.overrides()), fmu_dir)
    if res.error:
        raise RuntimeError(f"{run.key}: {res.error}")
    write_csv(res, csv_dir / f"{run.key}.csv")
    t, w = res.time, res["motor.omega"]
    m = step_metrics(t, w, res["itae.omega"], run, res["ideal.omega"])
    m.update(controller=run.controller, reference=run.reference, load_torque=run.load_torque,
             load_on=run.load_on if run.load_on < STOP else None, figure=run.figure,
             loaded_start=run.loaded_start if run.load_torque and run.load_on <= 0 else None,
             max_command_V=float(np.max(np.abs(res["controller.u"]))),
             max_load_pressure_bar=float(np.max(res["motor.p_L"]) * 1e-5))
    return m, (run, t, w, res["itae.omega"], res["ideal.omega"], res["load.T_L"])


def write_figures(out: Path, curves: dict) -> None:
    for fig, title in FIG_TITLES.items():
        items = []
        for run, t, w, itae, ideal, torque in curves.values():
            if run.figure == fig:
                lab = f"{CONTROLLERS[run.controller]}, R = {run.reference:g} rad/s"
                if run.load_torque:
                    lab += f", T_L = {run.load_torque:g} N.m"
                    if run.load_on <= 0:
                        lab += f" ({run.loaded_start} start)"
                items.append((lab, t, w, itae, ideal, torque))
        if items:
            figure(out / f"{fig}_kim1992.png", title, items)


def reproduce(out: Path, fmu_dir: Path | None = None, show_progress: bool = True,
              loaded_start: str = "equilibrium") -> dict:
    """Run every analogue of Figs. 7-14, write figures, CSVs, ``metrics.json`` and ``report.md``."""
    out = Path(out)
    (out / "csv").mkdir(parents=True, exist_ok=True)
    all_runs = runs(loaded_start)
    bar = Progress("kim1992", delay=0.0) if show_progress else None
    metrics, curves = {}, {}
    for i, run in enumerate(all_runs):
        metrics[run.key], curves[run.key] = simulate_run(run, fmu_dir, out / "csv")
        if bar:
            bar((i + 1) / len(all_runs))
    write_figures(out, curves)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "report.md").write_text(report(metrics, loaded_start))
    return metrics


def _fmt(v, unit="", digits=3):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}{unit}"


def _list(values, unit="", digits=3):
    return "/".join(_fmt(v, "", digits) for v in values) + unit


#: the criteria the report's verdicts follow from (stated in the report next to each verdict)
CRITERIA = {
    "a": "Model #1's error at the end of the unloaded steps increases with R, and its mean error over the last "
         f"{LOADED_WINDOW_S:g} s of the load window increases with T_L",
    "b_removes": "Model #1 + integrator: every settled error below 1 % of R",
    "b_degrades": "the transient degrades away from the linearisation point if the deviation from the design's "
                  "own ideal response, as a share of R, exceeds its value at 10 rad/s by more than 1.5 times",
    "c_follows": "Model #2 follows ITAE at every operating point if the deviation from the ITAE prototype stays "
                 "below 10 % of R at every R and varies by less than 1.3 times between operating points",
    "c_rejects": f"Model #2 rejects the load if the speed is back within {100 * RECOVERY_BAND:g} % of R in less "
                 "than 0.5 s and its mean error while loaded is below 0.5 % of R",
}


def conclusions(metrics: dict) -> dict:
    """The paper's three conclusions: the numbers behind each and the verdict by :data:`CRITERIA`."""
    m = metrics
    t1 = [m[f"fig07_taylor_R{r:g}"] for r in (10, 30, 50)] + [m["extra_taylor_R150"]]
    t1_load = [m[f"fig08_taylor_R20_TL{tl:g}"] for tl in (5, 10)]
    err_r = [x["ss_error_end"] for x in t1]
    err_l = [x["error_while_loaded"] for x in t1_load]
    a = dict(error_end_R10_30_50_150=err_r, error_end_pct_of_R=[100 * x["ss_error_end"] / x["reference"] for x in t1],
             error_while_loaded_TL5_10=err_l, dip_TL5_10=[x["load_dip"] for x in t1_load],
             dip_other_controllers_TL5_10=[m[f"{f}_R20_TL{tl:g}"]["load_dip"] for f in
                                            ("fig10_taylor_integral", "fig12_feedback_linearization") for tl in (5, 10)])
    a["holds"] = bool(all(np.diff(err_r) > 0) and err_l[0] < err_l[1])
    ti = [m[f"fig09_taylor_integral_R{r:g}"] for r in (10, 30, 50)] + [m["fig13_taylor_integral_R150_TL0"]]
    ti_settled = ti + [m["fig13_taylor_integral_R150_TL5"]] + [m[f"fig10_taylor_integral_R20_TL{tl:g}"] for tl in (5, 10)]
    dev = [x["max_dev_from_ideal_pct"] for x in ti]
    b = dict(max_settled_error_pct=max(100 * abs(x["ss_error_end"]) / x["reference"] for x in ti_settled),
             dev_from_ideal_pct_R10_30_50_150=dev, rise_ms_R10_30_50_150=[x["rise_ms"] for x in ti],
             ideal_rise_ms=ti[0]["ideal_rise_ms"], rise_ms_R150_TL5=m["fig13_taylor_integral_R150_TL5"]["rise_ms"])
    b["removes"] = bool(b["max_settled_error_pct"] < 1.0)
    b["degrades_by_R"] = [bool(d > 1.5 * dev[0]) for d in dev]
    fl_un = [m[f"fig11_feedback_linearization_R{r:g}"] for r in (10, 30, 50)] + [m["fig13_feedback_linearization_R150_TL0"]]
    fl_loaded_start = m["fig13_feedback_linearization_R150_TL5"]
    follows = [x["max_dev_from_itae_pct"] for x in fl_un + [fl_loaded_start]]
    fl_steps = [m[f"fig12_feedback_linearization_R20_TL{tl:g}"] for tl in (5, 10)] + \
               [m[f"fig14_feedback_linearization_R150_TL{tl:g}"] for tl in (5, 10)]
    other = [v for k, v in m.items() if k.startswith("extra_") and "start_feedback" in k]
    c = dict(dev_from_itae_pct_R10_30_50_150_150loaded=follows,
             dev_from_ideal_pct_R10_30_50_150=[x["max_dev_from_ideal_pct"] for x in fl_un],
             loaded_start=fl_loaded_start["loaded_start"],
             other_start=dict(start=other[0]["loaded_start"], dev_from_itae_pct=other[0]["max_dev_from_itae_pct"],
                              min_speed=other[0]["min_speed"]) if other else None,
             recovery_s=[x["recovery_s"] for x in fl_steps],
             error_while_loaded_pct=[100 * x["error_while_loaded"] / x["reference"] for x in fl_steps],
             error_end_unloaded_pct=max(100 * abs(x["ss_error_end"]) / x["reference"] for x in fl_un))
    c["follows"] = bool(max(follows) < 10.0 and max(follows) / min(follows) < 1.3)
    c["rejects"] = bool(all(r is not None and r < 0.5 for r in c["recovery_s"])
                        and max(abs(e) for e in c["error_while_loaded_pct"]) < 0.5)
    return dict(a=a, b=b, c=c)


def _verdict(ok: bool) -> str:
    return "confirmed" if ok else "NOT confirmed"


def report(metrics: dict, loaded_start: str = "equilibrium") -> str:
    c = conclusions(metrics)
    a, b, cc = c["a"], c["b"], c["c"]
    lines = ["# Kim & Chang (1992) reproduced with the HydroServo FMUs", "",
             "All runs: scenario `velocity_step`, FMU co-simulation, plant exchange 0.1 ms, controller 5 ms,",
             "ITAE w = 50 rad/s, estimator ITAE w_1 = 5 rad/s (sec. 5.3), no D/A limit unless stated. Errors are",
             "R - omega. Runs with the load from t = 0 (Fig. 13 c/d) start "
             + ("at standstill with the load held (P_L = T_L/D_m, spool feeding the leakage; estimator at zero, "
                "which is that standstill in its Brunovsky coordinates)" if loaded_start == "equilibrium" else
                "from the zero state (P_L = 0: the load first turns the motor backwards)")
             + f"; the other start is run as `extra_*_start_*` (`reproduce kim1992 --loaded-start "
               f"{LOADED_STARTS[1 - LOADED_STARTS.index(loaded_start)]}` makes it the default).", "",
             "## The paper's conclusions, tested", ""]
    lines += [f"**(a) Model #1's steady-state error grows as the operating point leaves the linearisation point, "
              f"and with load: {_verdict(a['holds'])}.** Criterion: {CRITERIA['a']}. Error at the end, R = "
              f"10/30/50/150 rad/s: {_list(a['error_end_R10_30_50_150'], ' rad/s')}; as a share of R "
              f"{_list(a['error_end_pct_of_R'], ' %')}: flat from 10 to 50 rad/s, larger only at 150. Mean error "
              f"while 5/10 N.m act at 20 rad/s: {_list(a['error_while_loaded_TL5_10'], ' rad/s')}. The dip just "
              f"after the load step ({_list(a['dip_TL5_10'], ' rad/s')}) is not evidence for it: the other two "
              f"controllers dip as far ({_list(a['dip_other_controllers_TL5_10'], ' rad/s')}, integrator 5/10, "
              "Model #2 5/10), because the 0.24 s valve cannot react within the first milliseconds.", ""]
    degr = [f"{r:g}" for r, d in zip((10, 30, 50, 150), b["degrades_by_R"]) if d]
    lines += [f"**(b) The integrator removes the error: {_verdict(b['removes'])}; the transient degrades away from "
              f"the linearisation point: {'confirmed at ' + ', '.join(degr) + ' rad/s only' if degr else 'NOT confirmed'}"
              f".** Criteria: {CRITERIA['b_removes']}; {CRITERIA['b_degrades']}. Largest settled error "
              f"{_fmt(b['max_settled_error_pct'], ' %')} of R. Deviation from the design's own ideal response at "
              f"R = 10/30/50/150: {_list(b['dev_from_ideal_pct_R10_30_50_150'], ' %')} of R, so flat over the "
              f"experiment's 10-50 rad/s (the paper reads a degradation into its Fig. 9 there; this model does not "
              f"show one). Rise time 10/30/50/150: {_list(b['rise_ms_R10_30_50_150'], ' ms')} against the ideal "
              f"{_fmt(b['ideal_rise_ms'], ' ms')}; {_fmt(b['rise_ms_R150_TL5'], ' ms')} at 150 rad/s with 5 N.m "
              "from t = 0 (the paper: 'the rise time grows further').", ""]
    other = cc["other_start"]
    lines += [f"**(c) Model #2 follows the ITAE response at every operating point: {_verdict(cc['follows'])}; it "
              f"rejects the load without an integrator: {_verdict(cc['rejects'])}.** Criteria: {CRITERIA['c_follows']}; "
              f"{CRITERIA['c_rejects']}. Deviation from ITAE at R = 10/30/50/150 unloaded and 150 with 5 N.m from "
              f"t = 0 ({cc['loaded_start']} start): {_list(cc['dev_from_itae_pct_R10_30_50_150_150loaded'], ' %')} of R"
              + (f"; from the {other['start']} start the same run deviates {_fmt(other['dev_from_itae_pct'], ' %')}, "
                 f"because the motor first turns backwards to {_fmt(other['min_speed'], ' rad/s')}" if other else "")
              + ". From the design's own response on its exact triple-integrator model (unloaded): "
              f"{_list(cc['dev_from_ideal_pct_R10_30_50_150'], ' %')} of R; that remainder is the zero-order hold "
              "(the linearising law is exact only at the sample instants; between them the 350 rad/s motor mode "
              "and the 0.24 s valve lag move a(x) while u is held for 5 ms). After the load steps (20 rad/s 5/10 "
              "N.m, 150 rad/s 5/10 N.m): back within 2 % in " + _list(cc["recovery_s"], " s")
              + ", mean error while loaded " + _list(cc["error_while_loaded_pct"], " %") + " of R; unloaded steps "
              f"end within {_fmt(cc['error_end_unloaded_pct'], ' %')} of R.", ""]
    lines += ["## Every run", "", "Speeds and errors in rad/s.", "",
              "| run | rise ms | overshoot % | min speed | error @0.9 s | error @end | error loaded | max dev ITAE | "
              "max dev ideal | load dip | recovery s | max abs u V | max P_L bar |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, m in metrics.items():
        lines.append(f"| {k} | {_fmt(m['rise_ms'])} | {_fmt(m['overshoot_pct'])} | {_fmt(m['min_speed'])} | "
                     f"{_fmt(m['ss_error_0p9s'])} | {_fmt(m['ss_error_end'])} | {_fmt(m['error_while_loaded'])} | "
                     f"{_fmt(m['max_dev_from_itae'])} | {_fmt(m['max_dev_from_ideal'])} | {_fmt(m['load_dip'])} | "
                     f"{_fmt(m['recovery_s'])} | {_fmt(m['max_command_V'])} | {_fmt(m['max_load_pressure_bar'])} |")
    sat = metrics.get("extra_saturation_feedback_linearization_R50")
    free = metrics.get("fig11_feedback_linearization_R50")
    lines += ["", "## Modelling decisions and OCR corrections that change results", "",
              "* Eq. (9) prints `-D_m/J_t x2` in the speed equation; eq. (4) (`+D_m P_L`) is used (the printed sign "
              "makes the open loop a saddle).",
              "* Table 1 `C_1 = 1.34e-29` is `1.34e-9` (text under eq. 53); `C_0 K_v = 1.521e-9` is the flow gain "
              "C_vK_v of eq. (2); currents in A (the paper's mA).",
              "* Leakage `(C_0 + C_1 w) P_L^n`, n = 0.3, regularised as `P_L (P_L^2 + p_r^2)^((n-1)/2)` with "
              "p_r = 0.1 bar (the paper's `P_L^(n-1)` is singular at 0); friction and leakage made odd in speed.",
              "* The linearising law is derived from the plant functions by the chain rule (not transcribed from "
              "eqs. 20/26/51, which carry OCR defects); the controller knows T_L, as in the paper.",
              "* ITAE coefficients of eq. (38)/(44) with the corrected signs; K and L by pole placement; the "
              "closed forms (40)-(47) agree to 5e-4 (the paper rounds the ITAE roots). N by eq. (49) (= k1), not "
              "eq. (50) (w^3, only the h -> 0 limit).",
              "* Estimator (31) without the doubled `Gamma v(k)`; estimator poles at ITAE w_1 = 5 rad/s (sec. 5.3); "
              "sec. 4's 'one fifth of the system poles' is `--set controller.omega_e=10`.",
              "* Model #1: linearised at the valve null (K_q = C_vK_v sqrt(P_s), K_c = 0) with Table 1's constant "
              "B_m = 0.0103 and C_tm = 1.59e-13, no load torque; the integral variant uses the 4th-order ITAE "
              "polynomial and injects the reference through the integrator only.",
              "* J_t (Table 1) is the whole inertia; the Coulomb torque T_c = 0.117 N.m of sec. 5.2 is not in the "
              "paper's model (8) and is off.",
              f"* tau_v = 0.24 s (Table 1) is kept: inverting such a slow valve needs large commands -- the largest "
              f"|u| in these runs is {_fmt(max(m['max_command_V'] for m in metrics.values()), ' V')}, far beyond "
              f"the experiment's +-5 V D/A range. With the +-5 V limit (extra run) Model #2 at 50 rad/s deviates "
              f"{_fmt(sat['max_dev_from_itae_pct'] if sat else None, ' %')} of R from ITAE "
              f"(without: {_fmt(free['max_dev_from_itae_pct'] if free else None, ' %')}).",
              "* 150 rad/s needs about 2.9e-4 m^3/s, more than the pump (2.02e-4) or the valve rating (1.57e-4) "
              "supplies: as in the paper (sec. 5.4) these runs are simulation only; the spool goes far beyond its "
              "rated opening.", ""]
    return "\n".join(lines)
