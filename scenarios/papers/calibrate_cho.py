"""Calibration of the parameters the Cho (2001) thesis does not give.

Unknowns (with physically plausible bounds):

=====================  ==========================  ===================================================
parameter              bounds                      why
=====================  ==========================  ===================================================
supply_pressure P_s    3 ... 21 MPa                small power units of the period
discharge coeff. C_d   0.60 ... 0.72               sharp-edged spool orifices
spool_damping b_s      50 ... 2e4 N s/m            from a light spool to heavy viscous damping
viscous_friction b_p   50 ... 5e3 N s/m            piston seals of a 50 mm cylinder
solenoid gain K_A*K_sol 0.05 ... 20 N/V            0.1-1 A/V amplifiers, 1-20 N/A proportional solenoids
=====================  ==========================  ===================================================

Coulomb friction F_f does not enter the linear model nor shift a 5 V step noticeably; it is not
identifiable from the reported numbers and stays 0.

Targets (rise = 10 %-90 %, delay = 0-50 %, :func:`components.cho_linear.step_timing`):

* ``simulated`` (thesis sec. 3.1 and 3.3): force step rise 100 ms / delay 39 ms, position step rise
  100 ms / delay 29 ms, P-control breakaway at K_p = 2.7e-3 V/N;
* ``experiment`` (sec. 3.1): force step rise 84 ms / delay 40 ms, with the breakaway kept.

The fit (scipy.optimize.least_squares on relative residuals, log-scaled parameters) uses the linear
model G_fu, G_yu of Appendix A/B; the reproduction checks the result by co-simulation.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from components.cho_linear import ChoLinearParameters, breakaway_gain, g_fu, g_yu, linear_step_timing
from components.cylinder import default_parameters as cylinder_defaults
from components.loads import translational_defaults
from components.pressure_valve import default_parameters as valve_defaults

#: name -> (section, lower, upper)
UNKNOWNS = {
    "supply_pressure": ("pressure_valve", 3.0e6, 21.0e6),
    "discharge_coefficient": ("pressure_valve", 0.60, 0.72),
    "spool_damping": ("pressure_valve", 50.0, 2.0e4),
    "viscous_friction": ("cylinder", 50.0, 5.0e3),
    "solenoid_force_gain": ("pressure_valve", 0.05, 20.0),
}

#: where the fit starts (the hand-chosen set of the first release: 70 bar, sharp-edged orifices, b_s for a
#: 100 ms rise); fixed so that the calibration is reproducible
START = {"supply_pressure": 7.0e6, "discharge_coefficient": 0.61, "spool_damping": 7700.0,
         "viscous_friction": 1000.0, "solenoid_force_gain": 1.0}

#: weight of each target in the fit; the position delay contradicts the force delay (see explain())
WEIGHTS = {"position_step_delay_ms": 0.1}
#: pull towards the starting values (log scale): the five unknowns are more than the independent targets,
#: so without it the fit drifts along the flat directions to the bounds
PRIOR_WEIGHT = 0.02

TARGETS = {
    "simulated": {"force_step_rise_ms": 100.0, "force_step_delay_ms": 39.0, "position_step_rise_ms": 100.0,
                  "position_step_delay_ms": 29.0, "breakaway_Kp": 2.7e-3},
    "experiment": {"force_step_rise_ms": 84.0, "force_step_delay_ms": 40.0, "breakaway_Kp": 2.7e-3},
}


def linear_parameters(values: dict[str, float]) -> ChoLinearParameters:
    valve = {k: v for k, v in values.items() if UNKNOWNS.get(k, ("",))[0] == "pressure_valve"}
    cyl = {k: v for k, v in values.items() if UNKNOWNS.get(k, ("",))[0] == "cylinder"}
    if "supply_pressure" in valve:
        cyl.update(initial_pressure_a=valve["supply_pressure"] / 2, initial_pressure_b=valve["supply_pressure"] / 2)
    return ChoLinearParameters.from_parameters(valve_defaults(**valve), cylinder_defaults(**cyl),
                                               translational_defaults())


def linear_metrics(values: dict[str, float]) -> dict[str, float]:
    p = linear_parameters(values)
    gf, gy = g_fu(p), g_yu(p)
    fr, fd = linear_step_timing(gf)
    pr, pd = linear_step_timing(gy)
    return {"force_step_rise_ms": 1e3 * fr, "force_step_delay_ms": 1e3 * fd, "position_step_rise_ms": 1e3 * pr,
            "position_step_delay_ms": 1e3 * pd, "breakaway_Kp": breakaway_gain(gf)}


@dataclass
class Calibration:
    target_set: str
    values: dict[str, float]
    reached: dict[str, float]
    targets: dict[str, float]
    cost: float

    def residuals_pct(self) -> dict[str, float]:
        return {k: 100 * (self.reached[k] - v) / v for k, v in self.targets.items()}


def calibrate(target_set: str = "simulated", start: dict[str, float] | None = None) -> Calibration:
    """Fit the unknowns to one target set; deterministic (fixed start, no random restarts)."""
    targets = TARGETS[target_set]
    names = list(UNKNOWNS)
    lo = np.log([UNKNOWNS[n][1] for n in names])
    hi = np.log([UNKNOWNS[n][2] for n in names])
    x0 = np.log([(start or START)[n] for n in names])
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)

    def residual(x):
        vals = dict(zip(names, np.exp(x)))
        m = linear_metrics(vals)
        r = [WEIGHTS.get(k, 1.0) * (m[k] - v) / v for k, v in targets.items()]
        r += list(PRIOR_WEIGHT * (x - x0))
        return np.nan_to_num(np.array(r), nan=10.0)

    sol = least_squares(residual, x0, bounds=(lo, hi), x_scale=1.0, diff_step=1e-4, xtol=1e-10, ftol=1e-12,
                        max_nfev=400)
    values = dict(zip(names, (float(v) for v in np.exp(sol.x))))
    reached = linear_metrics(values)
    return Calibration(target_set, values, {k: reached[k] for k in reached}, targets, float(sol.cost))


def round_sig(x: float, digits: int = 4) -> float:
    if x == 0:
        return 0.0
    return float(f"{x:.{digits}g}")


def explain(cal: Calibration) -> list[str]:
    """Which reported numbers the model reaches together, which it cannot, and why."""
    lines = []
    res = cal.residuals_pct()
    for k, v in res.items():
        ok = abs(v) < 2.0
        lines.append(f"{k}: target {cal.targets[k]:g}, reached {cal.reached[k]:.4g} ({v:+.1f} %)"
                     + ("" if ok else "  <- not reached"))
    if "position_step_delay_ms" in cal.targets:
        lines.append("The position step cannot have a shorter delay than the force step: G_yu = G_fu / "
                     "(m_p s^2 + b_p s + k_p) and the load spring's mode is at about 500 Hz, so below 100 Hz "
                     "the two responses have the same shape (delays within 0.2 ms). The thesis's 39 ms vs "
                     "29 ms cannot both hold for this model; the fit weights the position delay by 0.1 and reports it as not reached.")
    if not math.isfinite(cal.cost):
        lines.append("fit did not converge")
    return lines


def write_defaults(cal: Calibration, path=None) -> None:
    """Make ``cal`` the default parameter set: rewrite the five values (and P_s/2 initial pressures) in
    ``components/params/cho2001.toml`` with their provenance."""
    import re

    from components.parameters import PARAM_DIR, reload_parameter_files

    path = path or PARAM_DIR / "cho2001.toml"
    text = path.read_text()
    new = {k: round_sig(v) for k, v in cal.values.items()}
    new["initial_pressure_a"] = new["initial_pressure_b"] = new["supply_pressure"] / 2
    for name, value in new.items():
        if name in UNKNOWNS:
            _, lo, hi = UNKNOWNS[name]
            src = (f"calibrated to the thesis's {cal.target_set} step/breakaway numbers by scenarios/papers/calibrate_cho.py, "
                   f"bounds {lo:g} to {hi:g}")
        else:
            src = "P_s/2: null equilibrium of the symmetric underlapped valve at v_i = 0"
        pattern = re.compile(rf'^({re.escape(name)}\s*=\s*\{{\s*value\s*=\s*)[^,]+(,\s*unit\s*=\s*"[^"]*",\s*'
                             rf'source\s*=\s*")[^"]*("\s*\}})', re.M)
        text, n = pattern.subn(lambda m: f"{m.group(1)}{value:.6g}{m.group(2)}{src}{m.group(3)}", text)
        if n != 1:
            raise RuntimeError(f"cannot find {name} in {path}")
    reached = ", ".join(f"{k} {v:.4g}" for k, v in cal.reached.items())
    text = re.sub(r'^provenance = .*$', f'provenance = "calibrated to the thesis\'s {cal.target_set} numbers by '
                  f'scenarios/papers/calibrate_cho.py from START; linear model reaches: {reached}"', text, count=1,
                  flags=re.M)
    path.write_text(text)
    reload_parameter_files()
