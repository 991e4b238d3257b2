"""Export a scenario as a self-contained ``.ssp`` and run it in other FMI masters.

* :func:`export_ssp` -- the FMUs plus SystemStructure.ssd: connections, inline parameter bindings (with the
  scenario's overrides applied) and one SignalSource FMU per experiment input signal, so a tool that knows
  nothing of our experiment files gets the whole closed loop;
* :func:`run_libcosim` -- DNV's libcosim (Open Simulation Platform) through ``libcosimpy``: fixed-step Jacobi;
* :func:`run_fmpy_ssp` -- FMPy's own ``simulate_ssp`` (fixed-step Jacobi; it ignores the SSD's parameter
  bindings, so they are passed as a parameter set).

Both masters exchange Jacobi-style at one step for every FMU; the interface-Jacobian coupling travels inside
the FMUs, so the exported scenarios stay stable there.
"""
from __future__ import annotations

import tempfile
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from components.registry import coupling_categories
from components.sources import KINDS

from ..catalogue import ResolvedScenario, resolve_scenario
from ..model import ComponentSpec, Connection, ScenarioError, SystemStructure
from ..master import expand_outputs
from ..ssp import export_source, write_ssd


def source_name(target: str) -> str:
    return "src_" + target.replace(".", "_")


def exported_structure(resolved: ResolvedScenario) -> SystemStructure:
    """The scenario's system with a SignalSource component for every input signal."""
    sysm = resolved.system
    comps = [ComponentSpec(c.name, c.fmu, dict(c.parameters)) for c in sysm.components]
    conns = list(sysm.connections)
    for target, sig in resolved.experiment.inputs.items():
        if sig.kind not in KINDS:
            raise ScenarioError(f"signal {sig.kind!r} on {target} cannot be exported; exportable: {', '.join(KINDS)}")
        params = {"kind": float(KINDS.index(sig.kind))}
        params.update({k: float(v) for k, v in sig.args.items()})
        comps.append(ComponentSpec(source_name(target), "SignalSource", params))
        conns.append(Connection(f"{source_name(target)}.y", target))
        companion = _rate_input(resolved, target)
        if companion and "rate" in coupling_categories(resolved.coupling) and \
                not any(c.dst == companion for c in conns):
            conns.append(Connection(f"{source_name(target)}.dy_dt", companion))
    return SystemStructure(sysm.name, comps, conns, sysm.description)


def _rate_input(resolved: ResolvedScenario, target: str) -> str | None:
    """The target FMU's rate input for a signal on ``target`` (``master.rate_companion``: the registry)."""
    from ..master import rate_companion

    return rate_companion(target, resolved.system.component(target.split(".", 1)[0]).fmu)


def export_ssp(name: str, out: Path, overrides: dict[str, Any] | None = None, fmu_dir: Path | None = None) -> Path:
    """Write ``out/<name>.ssp`` and return its path."""
    from fmpy import read_model_description

    from ..run import DEFAULT_FMU_DIR

    fmu_dir = Path(fmu_dir or DEFAULT_FMU_DIR)
    resolved = resolve_scenario(name, overrides or {})
    name = resolved.scenario.name          # an experiment file given by its path: its stem
    structure = exported_structure(resolved)
    # declare only the connected inputs and outputs: FMPy's simulate_ssp drives every declared input and
    # mis-assigns values to unconnected ones (seen: load.T_ext received load.omega)
    used = {ref for c in structure.connections for ref in (c.src, c.dst)}
    mds = {}
    for comp in structure.components:
        path = fmu_dir / f"{comp.fmu}.fmu"
        if not path.exists():
            raise ScenarioError(f"missing FMU {path}; build it with: python build_fmus.py")
        mds[comp.name] = read_model_description(str(path))
    resolved.experiment.outputs = expand_outputs(resolved.experiment.outputs, structure, mds)
    used |= set(resolved.experiment.outputs) | set(resolved.experiment.headline)   # outputs to record
    connectors = {}
    for comp in structure.components:
        md = mds[comp.name]
        connectors[comp.name] = {v.name: (v.causality, v.unit or "") for v in md.modelVariables
                                 if (v.causality == "output" or (v.causality == "input" and
                                                                 any(c.dst == f"{comp.name}.{v.name}"
                                                                     for c in structure.connections)))
                                 and f"{comp.name}.{v.name}" in used}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{name}.ssp"
    # one FMU copy per component, its start values set to the scenario's: a master that applies no
    # parameter bindings (or not the one parameter set they all belong to) still runs the scenario
    # every copy under a file name of its own (two SignalSources must not share SignalSource.fmu)
    sources = {c.name: export_source(c.name, c.fmu) for c in structure.components}
    with tempfile.TemporaryDirectory() as tmp:
        ssd = Path(tmp) / "SystemStructure.ssd"
        e = resolved.experiment
        descriptions = dict(resolved.scenario.ports)
        descriptions.update({(c.src, c.dst): f"signal {c.src} -> {c.dst}" for c in structure.connections
                             if c.src.startswith("src_")})
        write_ssd(structure, ssd, connectors, start_time=e.start_time, stop_time=e.stop_time, sources=sources,
                  descriptions=descriptions)
        with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
            z.write(ssd, "SystemStructure.ssd")
            for comp in structure.components:
                z.writestr(sources[comp.name], fmu_with_start_values(fmu_dir / f"{comp.fmu}.fmu", comp.parameters,
                                                                     copy_for=comp.name))
    return target


def fmu_with_start_values(fmu: Path, values: dict[str, float], copy_for: str = "") -> bytes:
    """``fmu`` with ``values`` as the start values of its parameters: in modelDescription.xml (what a tool
    shows and may set) and in ``resources/start_values.json`` (what the FMU itself starts from).

    ``copy_for``: the component the copy is for; the copy then gets a GUID (FMI 3.0: instantiation token)
    of its own, derived from the original's and that name: an importer that keeps one extraction per GUID
    (libcosim does) would otherwise run two copies of one FMU, e.g. two SignalSources, from one folder
    with one start_values.json."""
    import io
    import json
    import re
    import uuid

    from components.adapters.base import START_VALUES_FILE

    buf = io.BytesIO()
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml" and (values or copy_for):
                text = data.decode("utf-8")
                fmi3 = 'fmiVersion="3.0"' in text
                if copy_for:
                    key = "instantiationToken" if fmi3 else "guid"
                    text, n = re.subn(rf'(\s{key}=")([^"]*)(")', lambda m: m.group(1) + str(
                        uuid.uuid5(uuid.NAMESPACE_URL, f"{m.group(2)}/{copy_for}")) + m.group(3), text, count=1)
                    if n != 1:
                        raise ScenarioError(f"{fmu.name} has no {key} in its modelDescription.xml")
                for name, value in values.items():
                    pattern = re.compile(rf'(<Float64 name="{re.escape(name)}"[^>]*?start=")[^"]*(")' if fmi3 else
                                         rf'(<ScalarVariable name="{re.escape(name)}"[^>]*>\s*<Real[^>]*?start=")'
                                         rf'[^"]*(")', re.S)
                    text, n = pattern.subn(lambda m: f"{m.group(1)}{float(value):.17g}{m.group(2)}", text, count=1)
                    if n != 1:
                        raise ScenarioError(f"{fmu.name} has no parameter {name!r} with a start value")
                data = text.encode("utf-8")
            zout.writestr(item, data)
        if values:
            zout.writestr(f"resources/{START_VALUES_FILE}", json.dumps({k: float(v) for k, v in values.items()}))
    return buf.getvalue()


def _read_ssd_from_ssp(ssp: Path) -> SystemStructure:
    from ..ssp import read_ssd

    with tempfile.TemporaryDirectory() as tmp, zipfile.ZipFile(ssp) as z:
        z.extract("SystemStructure.ssd", tmp)
        return read_ssd(Path(tmp) / "SystemStructure.ssd")


def run_libcosim(ssp: Path, step_size: float, stop_time: float, outputs: list[str]) -> np.ndarray:
    """Run an exported .ssp in libcosim; record ``outputs`` ("instance.variable") at every step."""
    from fmpy import read_model_description
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimObserver import CosimObserver

    structure = _read_ssd_from_ssp(ssp)
    with tempfile.TemporaryDirectory() as tmp:
        with zipfile.ZipFile(ssp) as z:
            z.extractall(tmp)
        for comp in structure.components:
            version = read_model_description(str(Path(tmp) / comp.source)).fmiVersion
            if not version.startswith(("1", "2")):
                raise ScenarioError(f"libcosim loads FMI 1.0 and 2.0 FMUs only; {comp.name} is FMI {version} "
                                    "(export from the FMI 2.0 set, fmus/)")
        h_ns = int(round(step_size * 1e9))
        ex = CosimExecution.from_ssp_file(str(Path(tmp)), step_size=h_ns)
        obs = CosimObserver.create_time_series(buffer_size=int(stop_time / step_size) + 10)
        ex.add_observer(obs)
        refs = []
        for ref in outputs:
            inst, var = ref.split(".", 1)
            idx = ex.slave_index_from_instance_name(inst)
            if idx is None:
                raise ScenarioError(f"libcosim has no instance {inst!r}")
            comp = structure.component(inst)
            md = read_model_description(str(Path(tmp) / comp.source))
            vr = next(v.valueReference for v in md.modelVariables if v.name == var)
            obs.start_time_series(idx, vr, CosimVariableType.REAL)
            refs.append((ref, idx, vr))
        n = int(round(stop_time / step_size))
        # libcosim's observer holds no sample at the end time of simulate_until: run one step past
        # stop_time and keep the rows up to it (the last row was missing, which compare() held flat)
        if not ex.simulate_until((n + 1) * h_ns):
            raise RuntimeError("libcosim simulation failed")
        cols = {}
        times = None
        for ref, idx, vr in refs:
            t, _, vals = obs.time_series_real_samples(idx, vr, from_step=0, sample_count=n + 2)
            cols[ref] = np.asarray(vals, dtype=float)
            times = np.asarray(t, dtype=float) * 1e-9
        del ex
    keep = times <= stop_time + 0.5 * step_size
    out = np.zeros(int(keep.sum()), dtype=[("time", "f8")] + [(r, "f8") for r in outputs])
    out["time"] = times[keep]
    for r in outputs:
        out[r] = cols[r][:times.size][keep]
    return out


class _FMI3WithFMI2Names:
    """FMPy's ``FMU3Slave`` behind the FMI 2.0 method names that FMPy 0.3.32's ``simulate_ssp`` calls
    (it instantiates every FMU as ``FMU2Slave``): the start time goes from ``setupExperiment`` to
    ``enterInitializationMode``, ``setReal``/``getReal`` are ``setFloat64``/``getFloat64``."""

    def __init__(self, **kwargs):
        from fmpy.fmi3 import FMU3Slave

        self._slave = FMU3Slave(**kwargs)
        self._t0 = 0.0

    def instantiate(self):
        self._slave.instantiate()

    def setupExperiment(self, startTime=0.0, **_):
        self._t0 = startTime

    def enterInitializationMode(self):
        self._slave.enterInitializationMode(startTime=self._t0)

    def exitInitializationMode(self):
        self._slave.exitInitializationMode()

    def setReal(self, vr, values):
        self._slave.setFloat64(vr, values)

    def getReal(self, vr):
        return self._slave.getFloat64(vr)

    def doStep(self, currentCommunicationPoint, communicationStepSize):
        self._slave.doStep(currentCommunicationPoint, communicationStepSize)

    def terminate(self):
        self._slave.terminate()

    def freeInstance(self):
        self._slave.freeInstance()


class _FMPySSPForBothEditions:
    """While active, FMPy's SSP runner instantiates FMI 3.0 FMUs through :class:`_FMI3WithFMI2Names` and
    reads and writes their Float64 variables as it does FMI 2.0 Reals; FMI 2.0 FMUs run as before."""

    def __enter__(self):
        import fmpy.ssp.simulation as sim
        from fmpy import read_model_description

        self._sim, self._saved = sim, (sim.FMU2Slave, sim.get_value, sim.set_value)
        fmu2, get_value, set_value = self._saved

        def slave(**kwargs):
            md = read_model_description(kwargs["unzipDirectory"], validate=False)
            return _FMI3WithFMI2Names(**kwargs) if md.fmiVersion.startswith("3") else fmu2(**kwargs)

        def as_fmi2(component, name):
            v = component.variables[name]
            if v.type == "Float64":
                import copy
                v = copy.copy(v)
                v.type = "Real"
                component.variables[name] = v

        sim.FMU2Slave = slave
        sim.get_value = lambda c, n: (as_fmi2(c, n), get_value(c, n))[1]
        sim.set_value = lambda c, n, value: (as_fmi2(c, n), set_value(c, n, value))[1]
        return self

    def __exit__(self, *exc):
        self._sim.FMU2Slave, self._sim.get_value, self._sim.set_value = self._saved
        return False


def run_fmpy_ssp(ssp: Path, step_size: float, stop_time: float, outputs: list[str],
                 bindings: bool = True) -> np.ndarray:
    """Run an exported .ssp with ``fmpy.ssp.simulation.simulate_ssp`` (FMI 2.0 or FMI 3.0 FMUs).

    FMPy ignores the SSD's parameter bindings: with ``bindings`` they are passed as a parameter set,
    without, the FMUs run on the start values the export wrote into them (a master that applies none).
    FMPy 0.3.32's runner knows only FMI 1.0 and 2.0; FMI 3.0 FMUs get their FMI 3.0 calls through
    :class:`_FMPySSPForBothEditions` (its loop, connections and recording stay FMPy's).
    """
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import Parameter, ParameterSet

    structure = _read_ssd_from_ssp(ssp)
    pset = None
    if bindings:
        pset = ParameterSet()
        pset.parameters = []
        for comp in structure.components:
            for name, value in comp.parameters.items():
                pset.parameters.append(Parameter(name=f"{comp.name}.{name}", type="Real", value=value))
    with _FMPySSPForBothEditions():
        res = simulate_ssp(str(ssp), stop_time=stop_time, step_size=step_size, parameter_set=pset)
    # FMPy records the outputs after each step at the step's start time: shift to the end of the step
    out = np.zeros(res.size, dtype=[("time", "f8")] + [(r, "f8") for r in outputs])
    out["time"] = res["time"] + step_size
    for r in outputs:
        out[r] = res[r]
    return out


def compare(ours, theirs, columns: list[str]) -> dict[str, float]:
    """Max difference / range of ours, per column, on our time grid (theirs interpolated)."""
    out = {}
    for c in columns:
        b = np.interp(ours["time"], theirs["time"], theirs[c])
        rng = float(np.ptp(ours[c]))
        out[c] = float(np.max(np.abs(ours[c] - b)) / rng) if rng > 0 else float(np.max(np.abs(ours[c] - b)))
    return out
