"""The two design studies shipped as examples (``python -m scenarios sweep --study NAME``).

* ``cho_kp`` -- Cho's P force loop swept over K_p by co-simulation; the steady-state error and the stability
  boundary found by simulation beside the root-locus prediction of the linear model G_fu.
* ``kim_robustness`` -- Monte Carlo of Kim & Chang's three controllers with +-20 % errors in the friction
  and leakage coefficients, bulk modulus, valve time constant and inertia of the *plant* (the controllers
  keep the nominal model), the robustness study the paper's conclusion (5) asks for.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from .. import files
from ..tools.sweep import check_runs, parse_grid, run_sweep, summarize
from .stability import GROWTH_LIMIT

#: the root locus is a continuous, unsaturated analysis: sample at the plant step and open the amplifier limit
CHO_KP = dict(scenario="force_p_control",
              base={"reference": 200.0, "stop_time": 0.2, "controller.sample_time": 1e-4, "controller.step": 1e-4,
                    "controller.u_min": -1e6, "controller.u_max": 1e6},
              grid="Kp=5e-4:100:30:log")
KIM_FACTORS = {
    "friction": ("motor.friction_b0", "motor.friction_b1", "motor.friction_b2"),
    "leakage": ("motor.leakage_c0", "motor.leakage_c1"),
    "bulk_modulus": ("motor.bulk_modulus",),
    "valve_time_constant": ("servovalve.time_constant",),
    "inertia": ("motor.rotor_inertia",),
}
KIM_BASE = dict(reference=50.0, load_torque=5.0, load_on=1.0, load_off=1.5, stop_time=2.0)
CONTROLLERS = ("feedback_linearization", "taylor", "taylor_integral")


def _linear_limits(g) -> tuple[float, float]:
    """Stability limits of P control ``K g``: continuous root locus, and sampled with a zero-order hold."""
    import control

    ks = np.geomspace(1e-4, 1e3, 4000)
    stable = [bool(np.all(np.real(control.feedback(k * g, 1).poles()) < 0)) for k in ks]
    k_crit = float(ks[np.argmin(stable)]) if not all(stable) else math.inf
    pd = control.c2d(control.ss(g), CHO_KP["base"]["controller.sample_time"], "zoh")
    stable_d = [bool(np.max(np.abs(control.feedback(k * pd, 1).poles())) < 1) for k in ks]
    return k_crit, float(ks[np.argmin(stable_d)]) if not all(stable_d) else math.inf


def _sweep_limit(res) -> tuple[float, float]:
    """Largest stable and smallest unstable K_p of the co-simulated grid (the rule of ``stability``)."""
    bad = {r["settings"]["Kp"] for r in res.records if r["status"] != "ok"
           or r["metrics"].get("tail_growth", 1.0) > GROWTH_LIMIT or r["metrics"].get("overshoot_pct", 0.0) > 100.0}
    k_unstable = min(bad) if bad else math.inf
    good = [r["settings"]["Kp"] for r in res.records if r["settings"]["Kp"] not in bad and r["settings"]["Kp"] < k_unstable]
    return (max(good) if good else 0.0), k_unstable


def cho_limits(k_stable: float, k_unstable: float, fmu_dir=None, ode: bool = True) -> dict[str, tuple[float, float]]:
    """The co-simulated and the one-ODE stability limits, each bracketed to 1 % by bisection from the sweep's
    bracket (the one-ODE search starts from the co-simulated limit widened by 25 %)."""
    from .stability import boundary, cosim_unstable, ode_unstable

    base = CHO_KP["base"]
    out = {"co-simulation": boundary(lambda k: cosim_unstable(k, base, fmu_dir), k_stable, k_unstable)}
    if ode:
        lo, hi = out["co-simulation"]
        out["one ODE"] = boundary(lambda k: ode_unstable(k, base), lo / 1.25, hi * 1.25)
    return out


def cho_kp(out: Path, workers=None, scheduler=None, fmu_dir=None, progress=True, ode: bool = True) -> str:
    import control

    from components.cho_linear import g_fu
    from .reproduce_cho import linear_model

    points = [dict(CHO_KP["base"], **p) for p in parse_grid([CHO_KP["grid"]])]
    res = run_sweep(CHO_KP["scenario"], points, out, workers, scheduler, fmu_dir, progress, label="cho_kp")
    g = g_fu(linear_model())
    g0 = float(control.dcgain(g))
    k_crit, k_crit_d = _linear_limits(g)
    k_stable, k_sim = _sweep_limit(res)
    limits = cho_limits(k_stable, k_sim, fmu_dir, ode) if math.isfinite(k_sim) and k_stable > 0 else {}
    ok = sorted((r for r in res.records if r["status"] == "ok"), key=lambda r: r["settings"]["Kp"])
    text = _cho_study_text(ok, g, g0, k_crit, k_crit_d, limits)
    files.write_text(Path(out) / "study.md", text)
    files.write_text(Path(out) / "limits.json", json.dumps(dict(root_locus=k_crit, sampled_linear=k_crit_d,
                                                           **{k.replace(" ", "_").replace("-", "_"): v
                                                              for k, v in limits.items()}), indent=2))
    _plot_cho(out, ok, g0, k_crit, k_sim, k_crit_d)
    found = "; ".join(f"{name} {lo:.4g}-{hi:.4g} V/N" for name, (lo, hi) in limits.items())
    return summarize(res, "grid") + "\n" + (f"stability limit: continuous root locus {k_crit:.4g} V/N, sampled "
                                            f"linear {k_crit_d:.4g} V/N" + (f", {found}" if found else ""))


def _cho_study_text(ok, g, g0, k_crit, k_crit_d, limits) -> str:
    import control

    rows = ["| K_p V/N | e_ss simulated | e_ss linear 1/(1+K G0) | overshoot % | growth at end | root locus stable |",
            "|---|---|---|---|---|---|"]
    for r in ok:
        k = r["settings"]["Kp"]
        if "steady_state_error" not in r["metrics"]:
            continue
        st = bool(np.all(np.real(control.feedback(k * g, 1).poles()) < 0))
        rows.append(f"| {k:.3g} | {r['metrics']['steady_state_error']:.4f} | {1 / (1 + k * g0):.4f} | "
                    f"{r['metrics']['overshoot_pct']:.1f} | {r['metrics']['tail_growth']:.3g} | {st} |")
    table = ["| analysis | stability limit K_p [V/N] |", "|---|---|",
             f"| continuous root locus of G_fu | {k_crit:.4g} |",
             f"| G_fu sampled at 0.1 ms with zero-order hold (linear) | {k_crit_d:.4g} |"]
    for name, (lo, hi) in limits.items():
        what = ("same nonlinear equations as one ODE, controller sampled at 0.1 ms (Radau between samples)"
                if name == "one ODE" else "FMU co-simulation at 0.1 ms")
        table.append(f"| {what} | {lo:.4g} - {hi:.4g} |")
    agree = ""
    if "one ODE" in limits and "co-simulation" in limits:
        c, o = (math.sqrt(a * b) for a, b in (limits["co-simulation"], limits["one ODE"]))
        agree = (f" The co-simulated limit is {100 * (c / o - 1):+.1f} % from the one-ODE loop's: the valve steps "
                 "before the cylinder and hands over its flow with the time it was evaluated at, so the cylinder "
                 "gets the valve's response to the same step's command and the exchange adds no delay.")
    return "\n".join([
        "# Cho P force loop: K_p sweep by co-simulation vs the root locus and the one-ODE loop", "",
        "Controller sampled at the 0.1 ms plant step, no amplifier limit, reference 200 N. A run is unstable if "
        "its force stops being finite, exceeds 20 times the reference, swings beyond 100 % overshoot into the end "
        "stops, or its oscillation still grows at the end (last tenth over the tenth before it > 1.05). The limits "
        "of the two simulations are bracketed by bisection to 1 %.", ""] + table + ["",
        "The instability sits at the 2.3 kHz hydraulic mode, where the 0.1 ms sampled controller adds most of its "
        "phase lag (hence the sampled limits far below the continuous one)." + agree + " At the thesis's gains "
        "(K_p <= 11.7e-3 V/N, some 300 times lower) none of this matters.", "",
        f"Steady-state error predicted as 1/(1 + K_p G_fu(0)), G_fu(0) = {g0:.4g} N/V.", ""] + rows + [""])


def _plot_cho(out, ok, g0, k_crit, k_sim, k_crit_d):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in ok if r["metrics"].get("tail_growth", 1.0) <= 1.05 and r["metrics"].get("overshoot_pct", 0) <= 100
          and "steady_state_error" in r["metrics"]]
    k = np.array([r["settings"]["Kp"] for r in ok])
    e = np.array([r["metrics"]["steady_state_error"] for r in ok])
    kk = np.geomspace(k.min(), k.max(), 200)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.semilogx(k, 100 * e, "o", label="co-simulation")
    ax.semilogx(kk, 100 / (1 + kk * g0), "-", label="linear: 1/(1 + K_p G_fu(0))")
    for x, lab, st in ((k_crit, "root-locus limit", "--"), (k_crit_d, "sampled linear limit", "-."),
                       (k_sim, "first growing run", ":")):
        if math.isfinite(x):
            ax.axvline(x, ls=st, color="r", label=f"{lab} {x:.3g}")
    ax.set_xlabel("K_p [V/N]")
    ax.set_ylabel("steady-state error [%]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    files.write_with(Path(out) / "cho_kp_study.png", lambda t: fig.savefig(t, dpi=110, format="png"))
    plt.close(fig)


def kim_points(runs_per_controller: int, seed: int = 7) -> list[dict]:
    from ..reference import component_parameters
    from ..catalogue import resolve_scenario

    base = resolve_scenario("velocity_step", {})
    nominal = {}
    for keys in KIM_FACTORS.values():
        for key in keys:
            inst, var = key.split(".", 1)
            nominal[key] = float(component_parameters(base, inst)[var])
    rng = np.random.default_rng(seed)
    points = []
    for i in range(runs_per_controller):
        factors = {name: float(rng.uniform(0.8, 1.2)) for name in KIM_FACTORS}
        for ctrl in CONTROLLERS:
            p = dict(KIM_BASE, controller=ctrl)
            for name, keys in KIM_FACTORS.items():
                for key in keys:
                    p[key] = nominal[key] * factors[name]
            points.append(p)
    return points


def kim_robustness(out: Path, runs: int = 30, workers=None, scheduler=None, fmu_dir=None, progress=True) -> str:
    points = kim_points(check_runs(runs, what="runs"))
    res = run_sweep("velocity_step", points, out, workers, scheduler, fmu_dir, progress, label="kim_robustness")
    ok = [r for r in res.records if r["status"] == "ok"]
    stats = {}
    for ctrl in CONTROLLERS:
        rs = [r for r in ok if r["settings"]["controller"] == ctrl]
        stats[ctrl] = {}
        for m in ("ss_error_0p9s", "overshoot_pct", "recovery_s", "load_dip"):
            v = np.array([r["metrics"].get(m, np.nan) for r in rs], dtype=float)
            fin = v[np.isfinite(v)]
            stats[ctrl][m] = dict(n=int(v.size), not_recovered=int(v.size - fin.size),
                                  mean=float(np.mean(fin)) if fin.size else None,
                                  p5=float(np.percentile(fin, 5)) if fin.size else None,
                                  p95=float(np.percentile(fin, 95)) if fin.size else None)
    files.write_text(Path(out) / "study.json", json.dumps(stats, indent=2))
    lines = ["# Kim & Chang robustness: +-20 % plant errors, nominal controllers", "",
             f"{runs} random plants (uniform +-20 % on {', '.join(KIM_FACTORS)}), each with the three controllers; "
             "R = 50 rad/s, 5 N.m from 1 s to 1.5 s.", "",
             "| controller | metric | mean | 5 % | 95 % | not recovered |", "|---|---|---|---|---|---|"]
    for ctrl, ms in stats.items():
        for m, s in ms.items():
            f = lambda x: "n/a" if x is None else f"{x:.4g}"
            lines.append(f"| {ctrl} | {m} | {f(s['mean'])} | {f(s['p5'])} | {f(s['p95'])} | {s['not_recovered']} |")
    files.write_text(Path(out) / "study.md", "\n".join(lines) + "\n")
    _plot_kim(out, ok)
    return summarize(res, "sample")


def _plot_kim(out, ok):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5))
    for ax, m in zip(axes, ("ss_error_0p9s", "overshoot_pct", "recovery_s")):
        for ctrl in CONTROLLERS:
            v = np.array([r["metrics"].get(m, np.nan) for r in ok if r["settings"]["controller"] == ctrl], float)
            v = v[np.isfinite(v)]
            if v.size:
                ax.hist(v, bins=20, alpha=0.5, label=ctrl)
        ax.set_xlabel(m)
        ax.set_ylabel("runs")
        ax.legend(fontsize=7)
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    files.write_with(Path(out) / "kim_robustness_study.png", lambda t: fig.savefig(t, dpi=110, format="png"))
    plt.close(fig)


STUDIES = {"cho_kp": cho_kp, "kim_robustness": kim_robustness}
