"""The scenario catalogue: experiment files, named parameters and ``--set`` overrides.

A scenario is ``scenarios/experiments/<name>.toml``::

    description = "one line"
    circuit = "cho_open_loop"         # scenarios/circuits/<circuit>.toml (or a path); or
                                      # system = "name": a hand-written scenarios/systems/<name>.ssd
    reference = "cho"                 # monolithic reference model (scenarios.reference)
    stop_time = 0.3                   # s
    step_size = 1e-4                  # plant communication step, s
    order = [["controller"], ["valve", "cylinder", "load"]]   # optional: the circuit's step order
    outputs = ["cylinder.F", ...]
    headline = ["cylinder.F"]
    [steps]                           # per-instance communication steps, s
    controller = 5e-3
    [parameters.Kp]                   # a named parameter: --set Kp=...
    default = 1.7e-3
    unit = "V/N"
    description = "proportional gain"
    targets = ["controller.kp"]
    [inputs."valve.v_i"]              # a signal; "$name" refers to a named parameter
    type = "step"
    time = 0.0
    initial = 0.0
    final = "$amplitude"
    [hooks]                           # optional: what the engine cannot know ("package.module:function")
    derived = "scenarios.papers.kim_hooks:derived"   # (resolved, result) -> result with extra columns
    metrics = "scenarios.papers.kim_hooks:metrics"   # (resolved, result, generic) -> the sweep's metrics
    plot = "scenarios.papers.kim_hooks:plot"         # (ax, column, result, scale) -> None, per PNG panel

Hooks are checked for their form here and imported when first used (:mod:`scenarios.hooks`, which
documents each signature); a scenario without them gets the generic metrics and the plain plot.

``--set`` accepts a named parameter, ``stop_time``, ``step_size``,
``output_interval``, ``coupling``, ``<instance>.step`` or any FMU parameter as
``instance.parameter``.
"""
from __future__ import annotations

import copy
import math
import pickle
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from components.parameters import PARAM_DIR, reload_parameter_files

from .hooks import parse_hooks
from .model import Experiment, Scenario, ScenarioError, ScenarioParameter, Signal
from .signals import resolve
from .ssp import read_ssd

HERE = Path(__file__).resolve().parent
EXPERIMENT_DIR = HERE / "experiments"
SYSTEM_DIR = HERE / "systems"
CIRCUIT_DIR = HERE / "circuits"
EXPERIMENT_KEYS = ("stop_time", "step_size", "output_interval")
#: in the ``outputs`` setting: record every output of every instance and every input that is driven
ALL_OUTPUTS = "all"
#: ``order`` setting: the experiment file's groups, or one Jacobi group (how other masters step the FMUs)
ORDERS = ("experiment", "jacobi")


def scenario_names() -> list[str]:
    return sorted(p.stem for p in EXPERIMENT_DIR.glob("*.toml"))


_PARSED: dict[tuple, bytes] = {}
_PARAMS_SEEN: list[int] = []     # the parameter files' latest mtime when last looked at


def load_scenario(name: str) -> Scenario:
    """Read a scenario (experiment file and its SSD) by name; a copy of the parsed files, which are read
    again only when they change (a sweep resolves the same scenario thousands of times)."""
    path = Path(name).resolve() if str(name).endswith(".toml") else EXPERIMENT_DIR / f"{name}.toml"
    if not path.exists():
        raise ScenarioError(f"unknown scenario {name!r}; valid: {', '.join(scenario_names())} "
                            f"(or the path of an experiment file, NAME.toml)")
    if path.parent != EXPERIMENT_DIR:
        name = path.stem
    params = max((f.stat().st_mtime_ns for f in PARAM_DIR.glob("*.toml")), default=0)
    if _PARAMS_SEEN and _PARAMS_SEEN[0] != params:       # a parameter file was edited: read them again
        reload_parameter_files()
    _PARAMS_SEEN[:] = [params]
    watched = [*SYSTEM_DIR.glob("*.ssd"), *CIRCUIT_DIR.glob("*.toml"), *path.parent.glob("*.toml"),
               *_circuit_file(path)]
    key = (str(path), path.stat().st_mtime_ns, max((f.stat().st_mtime_ns for f in watched), default=0), params)
    hit = _PARSED.get(key)
    if hit is None:   # kept pickled: a fresh copy from bytes is 5 times faster than copy.deepcopy
        hit = _PARSED[key] = pickle.dumps(_parse_scenario(name, path), pickle.HIGHEST_PROTOCOL)
    return pickle.loads(hit)


_CIRCUIT_REF: dict[tuple[str, int], str] = {}


def _circuit_file(path: Path) -> list[Path]:
    """The circuit file an experiment file names by a path (watched for changes with it), if any; the
    experiment file is read for it once per version (a sweep resolves the same scenario thousands of times)."""
    key = (str(path), path.stat().st_mtime_ns)
    ref = _CIRCUIT_REF.get(key)
    if ref is None:
        try:
            with path.open("rb") as fh:
                ref = str(tomllib.load(fh).get("circuit", ""))
        except (OSError, tomllib.TOMLDecodeError):
            ref = ""
        _CIRCUIT_REF[key] = ref
    target = path.parent / ref
    return [target] if ref.endswith(".toml") and target.exists() else []


def _system(raw: dict, path: Path):
    """The experiment's system: its circuit expanded (and the circuit), or a hand-written SSD (and None)."""
    from .circuit import load_circuit

    if "circuit" in raw:
        ref = str(raw["circuit"])
        circuit = load_circuit(path.parent / ref if ref.endswith(".toml") else ref)
        return circuit.system(), circuit
    if "system" not in raw:
        raise ScenarioError(f"{path}: no circuit = \"...\" (or system = \"...\")")
    ref = str(raw["system"])
    return read_ssd(path.parent / ref if ref.endswith(".ssd") else SYSTEM_DIR / f"{ref}.ssd"), None


def _check_input_targets(scenario: Scenario) -> None:
    """Every ``[inputs."instance.variable"]`` names an input of a part (checked before what is left undriven,
    so a typo is reported as what it is)."""
    from components.registry import FMUS

    parts = {c.name: c.fmu for c in scenario.system.components}
    for target in scenario.experiment.inputs:
        inst, _, var = target.partition(".")
        if inst not in parts:
            raise ScenarioError(f"{scenario.name}: [inputs.\"{target}\"]: unknown component {inst!r}; valid: "
                                f"{', '.join(parts)}")
        spec = FMUS.get(parts[inst])
        if spec is not None and var not in {v.name for v in spec.inputs}:
            kind = "an output" if var in {v.name for v in spec.outputs} else "not a variable"
            raise ScenarioError(f"{scenario.name}: [inputs.\"{target}\"]: {var!r} is {kind} of {parts[inst]}; "
                                f"its inputs: {', '.join(v.name for v in spec.inputs)}")


def _check_driven(scenario: Scenario, circuit) -> None:
    """Every required signal input of the circuit's parts (a valve's command, a controller's reference and
    measurement) is connected or given a signal, before any FMU is loaded."""
    from components.registry import fmu as registry_fmu

    driven = {c.dst for c in scenario.system.connections} | set(scenario.experiment.inputs)
    for part in circuit.parts.values():
        for port in registry_fmu(part.fmu).ports:
            ref = f"{part.name}.{port.name}"
            if port.kind == "signal" and port.side == "in" and not port.optional and ref not in driven:
                raise ScenarioError(f"{scenario.name}: {ref} ({part.fmu}: {port.description}) is not driven; "
                                    f"connect it in the circuit or give it a signal [inputs.\"{ref}\"]")


def _parse_scenario(name: str, path: Path) -> Scenario:
    try:
        with path.open("rb") as fh:
            raw = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"cannot read experiment {path}: {exc}") from None
    system, circuit = _system(raw, path)
    for key in ("stop_time", "step_size"):
        if key not in raw:
            raise ScenarioError(f"{path}: no {key} = ... (seconds)")
    params = {}
    for pname, p in raw.get("parameters", {}).items():
        if not isinstance(p, dict) or "default" not in p:
            raise ScenarioError(f"{path}: [parameters.{pname}] has no default = ...")
        params[pname] = ScenarioParameter(pname, float(p["default"]), p.get("unit", ""), p.get("description", ""),
                                          tuple(p.get("targets", ())), tuple(p.get("choices", ())))
    inputs = {}
    for target, sig in raw.get("inputs", {}).items():
        if not isinstance(sig, dict) or "type" not in sig:
            raise ScenarioError(f"{path}: [inputs.\"{target}\"] has no type = ... (a signal: step, ramp, sine, "
                                f"constant, table ...)")
        sig = dict(sig)
        kind = sig.pop("type")
        inputs[target] = Signal(kind, sig)
    exp = Experiment(
        stop_time=float(raw["stop_time"]),
        step_size=float(raw["step_size"]),
        start_time=float(raw.get("start_time", 0.0)),
        steps={k: float(v) for k, v in raw.get("steps", {}).items()},
        order=[list(g) for g in raw.get("order", [])],
        inputs=inputs,
        outputs=list(raw.get("outputs", [])),
        # no headline: the first three outputs are plotted and compared (as Circuit.scenario does)
        headline=list(raw.get("headline", list(raw.get("outputs", []))[:3])),
        output_interval=raw.get("output_interval"),
    )
    if not exp.order and circuit is not None:
        exp.order = circuit.order()
    scenario = Scenario(name, raw.get("description", ""), system, exp, params, raw.get("reference", ""), str(path),
                        hooks=parse_hooks(raw.get("hooks"), str(path)))
    _check_input_targets(scenario)
    if circuit is not None:
        _check_driven(scenario, circuit)
        scenario.ports = circuit.port_of()
    return scenario


@dataclass
class ResolvedScenario:
    """A scenario with every override applied, ready to run."""

    scenario: Scenario
    values: dict[str, float]             #: named parameter values
    coupling: str = "interface_jacobian"
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def system(self):
        return self.scenario.system

    @property
    def experiment(self):
        return self.scenario.experiment


def parse_value(key: str, text: Any) -> Any:
    if isinstance(text, (int, float)):
        return float(text)
    if key in ("coupling", "order"):
        return str(text)
    if key == "outputs":
        items = text.split(",") if isinstance(text, str) else list(text)
        return [str(i).strip() for i in items if str(i).strip()]
    try:
        v = float(text)
    except ValueError:
        raise ScenarioError(f"{key}={text!r}: not a number") from None
    if not math.isfinite(v):
        raise ScenarioError(f"{key}={text!r}: not finite")
    return v


def _is_number(text: str) -> bool:
    try:
        float(text)
        return True
    except ValueError:
        return False


def settable(scenario: Scenario) -> list[tuple[str, str, str, str]]:
    """``(key, default, unit, description)`` of the scenario's named settings."""
    e = scenario.experiment
    rows = [(p.name, p.choices[int(p.default)] if p.choices else f"{p.default:g}", p.unit, p.description)
            for p in scenario.parameters.values()]
    rows += [("stop_time", f"{e.stop_time:g}", "s", "end of the run"),
             ("step_size", f"{e.step_size:g}", "s", "plant communication step"),
             ("coupling", "interface_jacobian", "", "interface_jacobian | zoh | categories joined by + "
                                                         "(value+point+slope+rate+time+edge)"),
             ("outputs", "", "", "extra variables to record: instance.variable,... or all"),
             ("order", "experiment", "", "experiment (valves before what they feed) | jacobi (every component in "
                                         "one group, as libcosim and FMPy's SSP runner step them)")]
    for name, h in e.steps.items():
        rows.append((f"{name}.step", f"{h:g}", "s", f"communication step of {name}"))
    return rows


def resolve_scenario(name: str | Scenario, overrides: dict[str, Any] | None = None,
                     copy_scenario: bool = True) -> ResolvedScenario:
    """Apply overrides (named parameters, experiment keys, ``instance.parameter``) to a scenario: a name or
    the path of an experiment file (read by :func:`load_scenario`), or a :class:`Scenario`, copied first
    unless ``copy_scenario`` is false (the caller's own copy, which the overrides then change)."""
    if isinstance(name, str):
        scenario = load_scenario(name)
    else:
        scenario = copy.deepcopy(name) if copy_scenario else name
    values = {p.name: p.default for p in scenario.parameters.values()}
    coupling = "interface_jacobian"
    e = scenario.experiment
    comp_names = [c.name for c in scenario.system.components]
    fmu_params: dict[str, dict[str, float]] = {}
    for key, raw in (overrides or {}).items():
        param = scenario.parameters.get(key)
        if param is not None and param.choices and isinstance(raw, str) and not _is_number(raw):
            if raw not in param.choices:
                raise ScenarioError(f"{key}={raw!r}: valid: {', '.join(param.choices)}")
            raw = param.choices.index(raw)
        value = parse_value(key, raw)
        if param is not None and param.choices and value not in range(len(param.choices)):
            raise ScenarioError(f"{key}={raw!r}: valid: {', '.join(param.choices)} (or 0..{len(param.choices) - 1})")
        if key in values:
            values[key] = value
        elif key in EXPERIMENT_KEYS:
            setattr(e, key, value)
        elif key == "coupling":
            coupling = value
        elif key == "outputs":
            for ref in value:
                if ref != ALL_OUTPUTS and (ref.count(".") != 1 or ref.split(".")[0] not in comp_names):
                    raise ScenarioError(f"outputs: {ref!r} is not instance.variable (instances: "
                                        f"{', '.join(comp_names)}) or {ALL_OUTPUTS!r}")
            e.outputs = e.outputs + [ref for ref in value if ref not in e.outputs]
        elif key == "order":
            if value not in ORDERS:
                raise ScenarioError(f"order={value!r}: valid: {', '.join(ORDERS)}")
            if value == "jacobi":
                e.order = []                       # one group: every component steps from the same inputs
        elif "." in key:
            inst, var = key.split(".", 1)
            if inst not in comp_names:
                raise ScenarioError(f"unknown component {inst!r} in {key!r}; valid: {', '.join(comp_names)}")
            if var == "step":
                e.steps[inst] = value
            else:
                fmu_params.setdefault(inst, {})[var] = value
        else:
            valid = sorted(values) + list(EXPERIMENT_KEYS) + ["coupling", "order", "outputs",
                                                              "<instance>.<parameter>"]
            raise ScenarioError(f"unknown setting {key!r}; valid: {', '.join(valid)}")
    for p in scenario.parameters.values():
        for target in p.targets:
            inst, var = target.split(".", 1)
            scenario.system.component(inst).parameters[var] = values[p.name]
    for inst, params in fmu_params.items():
        scenario.system.component(inst).parameters.update(params)
    for target, sig in e.inputs.items():
        e.inputs[target] = Signal(sig.kind, resolve(sig.args, values))
    return ResolvedScenario(scenario, values, coupling)
