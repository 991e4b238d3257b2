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

    def overrides(self) -> dict:
        return dict(controller=self.controller, reference=self.reference, load_torque=self.load_torque,
                    load_on=self.load_on, load_off=self.load_off, stop_time=STOP, **self.extra)


def runs() -> list[Run]:
    out = []
    for fig, ctrl in (("fig07", "taylor"), ("fig09", "taylor_integral"), ("fig11", "feedback_linearization")):
        for r in (10.0, 30.0, 50.0):
            out.append(Run(f"{fig}_{ctrl}_R{r:g}", fig, ctrl, r))
    for fig, ctrl in (("fig08", "taylor"), ("fig10", "taylor_integral"), ("fig12", "feedback_linearization")):
        for tl in (5.0, 10.0):
            out.append(Run(f"{fig}_{ctrl}_R20_TL{tl:g}", fig, ctrl, 20.0, tl))
    for ctrl in ("feedback_linearization", "taylor_integral"):
        for tl in (0.0, 5.0):         # Fig. 13: load from t = 0 on
            out.append(Run(f"fig13_{ctrl}_R150_TL{tl:g}", "fig13", ctrl, 150.0, tl, 0.0, 10 * STOP))
        for tl in (5.0, 10.0):        # Fig. 14: load applied at 1 s (and kept)
            out.append(Run(f"fig14_{ctrl}_R150_TL{tl:g}", "fig14", ctrl, 150.0, tl, 1.0, 10 * STOP))
    # the D/A limit of the experiment (+-5 V), absent from the paper's extended simulations
    out.append(Run("extra_saturation_feedback_linearization_R50", "extra", "feedback_linearization", 50.0,
                   extra={"controller.saturation": 5.0}))
    return out


def step_metrics(t: np.ndarray, w: np.ndarray, itae: np.ndarray, run: Run, ideal: np.ndarray) -> dict:
    r = run.reference
    i90 = np.searchsorted(t, 0.9)
    m = {}
    try:
        t10 = t[np.argmax(w >= 0.1 * r)]
        t90 = t[np.argmax(w >= 0.9 * r)]
        m["rise_ms"] = float(1e3 * (t90 - t10)) if np.any(w >= 0.9 * r) else None
    except ValueError:
        m["rise_ms"] = None
    before = t < (run.load_on if run.load_torque and run.load_on > 0 else t[-1] + 1)
    m["overshoot_pct"] = float(100 * max(0.0, (np.max(w[before]) - r) / r))
    m["ss_error_0p9s"] = float(r - w[min(i90, len(w) - 1)])
    m["ss_error_end"] = float(r - w[-1])
    m["max_dev_from_itae"] = float(np.max(np.abs(w[:i90] - itae[:i90])))
    m["max_dev_from_itae_pct"] = float(100 * m["max_dev_from_itae"] / r)
    m["max_dev_from_ideal"] = float(np.max(np.abs(w[:i90] - ideal[:i90])))
    m["max_dev_from_ideal_pct"] = float(100 * m["max_dev_from_ideal"] / r)
    if run.load_torque and 0 < run.load_on < t[-1]:
        after = t >= run.load_on
        m["load_dip"] = float(r - np.min(w[after & (t < min(run.load_off, t[-1]) + 1e-9)]))
        tol = 0.02 * r
        win = after & (t < min(run.load_off, t[-1]))
        tw, ww = t[win], w[win]
        bad = np.abs(ww - r) > tol
        if not bad.any():
            m["recovery_s"] = 0.0
        elif bad[-1]:
            m["recovery_s"] = None          # not back within 2 % before the load is removed
        else:
            m["recovery_s"] = float(tw[np.nonzero(bad)[0][-1] + 1] - run.load_on)
    else:
        m["load_dip"] = None
        m["recovery_s"] = None
    return m


def figure(path: Path, title: str, items: list[tuple]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(items)
    fig, axes = plt.subplots(n, 1, figsize=(7, 2.3 * n + 0.6), sharex=True, squeeze=False)
    for ax, (label, t, w, itae, ideal) in zip(axes[:, 0], items):
        ax.plot(t, w, label=label)
        ax.plot(t, itae, "k--", lw=0.9, label="ITAE prototype (w = 50 rad/s)")
        ax.plot(t, ideal, ":", color="tab:red", lw=1.0, label="same design on its exact model")
        ax.set_ylabel("speed [rad/s]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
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
    "extra": "Extra: Model #2 at 50 rad/s with the experiment's +-5 V D/A limit",
}


def reproduce(out: Path, fmu_dir: Path | None = None, show_progress: bool = True) -> dict:
    out = Path(out)
    (out / "csv").mkdir(parents=True, exist_ok=True)
    all_runs = runs()
    bar = Progress("kim1992", delay=0.0) if show_progress else None
    metrics, curves = {}, {}
    for i, run in enumerate(all_runs):
        resolved = resolve_scenario("velocity_step", run.overrides())
        res = simulate(resolved, fmu_dir)
        if res.error:
            raise RuntimeError(f"{run.key}: {res.error}")
        write_csv(res, out / "csv" / f"{run.key}.csv")
        t, w, itae = res.time, res["motor.omega"], res["itae.omega"]
        m = step_metrics(t, w, itae, run, res["ideal.omega"])
        m.update(controller=run.controller, reference=run.reference, load_torque=run.load_torque,
                 load_on=run.load_on if run.load_on < STOP else None, figure=run.figure,
                 max_command_V=float(np.max(np.abs(res["controller.u"]))),
                 max_load_pressure_bar=float(np.max(res["motor.p_L"]) * 1e-5))
        metrics[run.key] = m
        curves[run.key] = (run, t, w, itae, res["ideal.omega"])
        if bar:
            bar((i + 1) / len(all_runs))
    for fig, title in FIG_TITLES.items():
        items = []
        for key, (run, t, w, itae, ideal) in curves.items():
            if run.figure == fig:
                lab = f"{CONTROLLERS[run.controller]}, R = {run.reference:g} rad/s"
                if run.load_torque:
                    lab += f", T_L = {run.load_torque:g} N.m"
                items.append((lab, t, w, itae, ideal))
        if items:
            figure(out / f"{fig}_kim1992.png", title, items)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (out / "report.md").write_text(report(metrics))
    return metrics


def _fmt(v, unit="", digits=3):
    if v is None:
        return "n/a"
    return f"{v:.{digits}g}{unit}"


def conclusions(metrics: dict) -> dict:
    """The paper's three conclusions, tested on the metrics."""
    m = metrics
    t1 = [m[f"fig07_taylor_R{r:g}"]["ss_error_end"] for r in (10, 30, 50)]
    t1_load = [m[f"fig08_taylor_R20_TL{tl:g}"]["ss_error_0p9s"] for tl in (5, 10)]
    t1_load_on = [m[f"fig08_taylor_R20_TL{tl:g}"]["load_dip"] for tl in (5, 10)]
    a = bool(t1[0] < t1[1] < t1[2] and t1_load_on[0] < t1_load_on[1])
    ti = [m[f"fig09_taylor_integral_R{r:g}"] for r in (10, 30, 50)]
    ti150 = m["fig13_taylor_integral_R150_TL0"]
    ti150l = m["fig13_taylor_integral_R150_TL5"]
    b_ss = max(abs(x["ss_error_end"]) / x["reference"] for x in ti + [ti150, ti150l])
    b_dev = [x["max_dev_from_ideal_pct"] for x in ti] + [ti150["max_dev_from_ideal_pct"],
                                                          ti150l["max_dev_from_ideal_pct"]]
    b = bool(b_ss < 0.01 and b_dev[3] > 1.5 * b_dev[0])
    fl = [v for k, v in m.items() if v["controller"] == "feedback_linearization" and not k.startswith("extra")]
    unloaded = [x for x in fl if x["load_torque"] == 0.0]
    c_dev_itae = [x["max_dev_from_itae_pct"] for x in unloaded]
    c_dev = max(x["max_dev_from_ideal_pct"] for x in fl if x["load_on"] is None or x["load_on"] == 0.0)
    c_ss = max(abs(x["ss_error_end"]) / x["reference"] for x in fl)
    c_rec = [x["recovery_s"] for x in fl if x["load_dip"] is not None]
    # "follows ITAE at every operating point": the deviation does not grow with the operating point
    # (it is the sampling of the design), stays below 10 % of R, no steady-state error, load recovered
    c = bool(max(c_dev_itae) < 10.0 and max(c_dev_itae) / min(c_dev_itae) < 1.3 and c_ss < 0.005
             and all(r is not None and r < 0.5 for r in c_rec))
    c_dev_itae = max(c_dev_itae)
    return dict(
        a=dict(holds=a, taylor_ss_error_end_R10_30_50=t1, taylor_R20_error_0p9s_TL5_10=t1_load,
               taylor_R20_load_dip_TL5_10=t1_load_on),
        b=dict(holds=b, integral_max_rel_ss_error=b_ss, integral_max_dev_from_ideal_pct_R10_30_50_150_150load=b_dev),
        c=dict(holds=c, fl_max_dev_from_ideal_pct=c_dev, fl_max_dev_from_itae_pct=c_dev_itae,
               fl_max_rel_ss_error=c_ss, fl_recovery_s=c_rec),
    )


def report(metrics: dict) -> str:
    c = conclusions(metrics)
    lines = ["# Kim & Chang (1992) reproduced with the HydroServo FMUs", "",
             "All runs: scenario `velocity_step`, FMU co-simulation, plant exchange 0.1 ms, controller 5 ms,",
             "ITAE w = 50 rad/s, estimator ITAE w_1 = 5 rad/s (sec. 5.3), no D/A limit unless stated.", "",
             "## The paper's conclusions, tested", ""]
    a, b, cc = c["a"], c["b"], c["c"]
    lines += [f"**(a) Model #1's steady-state error grows with speed and with load: "
              f"{'confirmed' if a['holds'] else 'NOT confirmed'}.** Error at the end, R = 10/30/50 rad/s: "
              + ", ".join(_fmt(x, " rad/s") for x in a["taylor_ss_error_end_R10_30_50"])
              + "; at 20 rad/s the speed drop under 5/10 N.m: "
              + ", ".join(_fmt(x, " rad/s") for x in a["taylor_R20_load_dip_TL5_10"]) + ".", ""]
    lines += [f"**(b) The integrator removes it, but the transient degrades away from the linearisation point: "
              f"{'confirmed' if b['holds'] else 'NOT confirmed'}.** Largest remaining relative error "
              f"{_fmt(100 * b['integral_max_rel_ss_error'], ' %')}; largest deviation from what the same design "
              "gives on its exact linear model (% of R) at R = 10/30/50/150/150 with 5 N.m from t = 0: "
              + ", ".join(_fmt(x, " %") for x in b["integral_max_dev_from_ideal_pct_R10_30_50_150_150load"]) + ".", ""]
    lines += [f"**(c) Model #2 follows the ITAE response at every operating point and rejects the load without an "
              f"integrator: {'confirmed' if cc['holds'] else 'NOT confirmed'}.** Largest deviation from the ITAE "
              f"prototype {_fmt(cc['fl_max_dev_from_itae_pct'], ' %')} of R over the unloaded steps 10-150 rad/s, "
              "the same share at every operating point (see the table: it does not grow with R, unlike Model #1 "
              "with integrator); from the design's own response on its exact triple-integrator model "
              f"{_fmt(cc['fl_max_dev_from_ideal_pct'], ' %')} of R (also with 5 N.m from t = 0). That remainder is the "
              "zero-order hold: the linearising law is exact only at the sample instants, and between them the "
              "350 rad/s motor mode and the 0.24 s valve lag move a(x) while u is held for 5 ms. Largest "
              f"relative steady-state error {_fmt(100 * cc['fl_max_rel_ss_error'], ' %')}, recovery to 2 % after "
              "the load step: " + ", ".join(_fmt(x, " s") for x in cc["fl_recovery_s"]) + ".", ""]
    lines += ["## Every run", "", "| run | rise ms | overshoot % | error @0.9 s | error @end | max dev ITAE | max dev ideal | "
              "load dip | recovery s | max |u| V | max P_L bar |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    for k, m in metrics.items():
        lines.append(f"| {k} | {_fmt(m['rise_ms'])} | {_fmt(m['overshoot_pct'])} | {_fmt(m['ss_error_0p9s'])} | "
                     f"{_fmt(m['ss_error_end'])} | {_fmt(m['max_dev_from_itae'])} | {_fmt(m['max_dev_from_ideal'])} | {_fmt(m['load_dip'])} | "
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
              "* ITAE coefficients of eq. (38)/(44) with the signs of NOTES.md; K and L by pole placement; the "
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
