"""One FMU per scenario: a container FMU (FMPy's ``fmpy.container_fmu``) holding a whole closed loop.

The container steps its nested FMUs with a fixed internal step (the scenario's plant step) in Jacobi order and
exposes every recorded signal of the scenario as an output.  The scenario's parameter overrides and input
signals travel as nested SignalSource FMUs and start values, as in the ``.ssp`` export.

FMPy 0.3.32 writes connection types as ``Real`` while its container runtime expects ``Float64`` (the
configuration is corrected after writing), and the runtime reserves value reference 0 for time (a ``time``
variable comes first).
"""
from __future__ import annotations

import json
import tempfile
import uuid
import zipfile
from pathlib import Path
from typing import Any

from ..catalogue import resolve_scenario
from ..master import expand_outputs
from .interop import exported_structure, fmu_with_start_values
from ..model import ScenarioError
from ..ssp import export_source


def export_container(name: str, out: Path, overrides: dict[str, Any] | None = None,
                     fmu_dir: Path | None = None) -> Path:
    from ..run import DEFAULT_FMU_DIR

    fmu_dir = Path(fmu_dir or DEFAULT_FMU_DIR)
    resolved = resolve_scenario(name, overrides or {})
    name = resolved.scenario.name          # an experiment file given by its path: its stem
    structure = exported_structure(resolved)
    e = resolved.experiment
    with tempfile.TemporaryDirectory() as tmp:
        return _export(name, Path(out), resolved, structure, e, fmu_dir, Path(tmp))


def _export(name, out, resolved, structure, e, fmu_dir, tmp):
    from fmpy import read_model_description
    from fmpy.container_fmu import Configuration
    from fmpy.container_fmu.cli import create_container_fmu
    from fmpy.container_fmu.config import Component, Connection
    from fmpy.model_description import CoSimulation, DefaultExperiment, ModelDescription, ModelVariable

    comps, mds = {}, {}
    copies = tmp / "fmus"
    copies.mkdir()
    for c in structure.components:
        path = fmu_dir / f"{c.fmu}.fmu"
        if not path.exists():
            raise ScenarioError(f"missing FMU {path}; build it with: python build_fmus.py")
        md = read_model_description(str(path))
        if not md.fmiVersion.startswith("2"):
            raise ScenarioError(f"{path} is an FMI {md.fmiVersion} FMU; the container export (an FMI 2.0 "
                                "FMU) nests FMI 2.0 FMUs only, the set it was tested with: export from fmus/")
        # the container extracts each nested FMU under resources/<file stem>: every component gets a copy
        # under a name of its own (two SignalSources), with the scenario's values as its start values
        copy = copies / Path(export_source(c.name, c.fmu)).name
        copy.write_bytes(fmu_with_start_values(path, c.parameters, copy_for=c.name))
        mds[c.name] = read_model_description(str(copy))
        comps[c.name] = Component(name=c.name, filename=copy, modelDescription=mds[c.name])

    def var(inst: str, name: str):
        return next(v for v in mds[inst].modelVariables if v.name == name)

    md = ModelDescription(fmiVersion="2.0", modelName=f"{name}_container", instantiationToken=str(uuid.uuid4()),
                          description=f"scenario {name} as one FMU ({resolved.scenario.description})",
                          generationTool="HydroServo FMUs (fmpy.container_fmu)")
    md.coSimulation = CoSimulation(modelIdentifier="container_fmu", fixedInternalStepSize=e.step_size)
    md.defaultExperiment = DefaultExperiment(startTime=e.start_time, stopTime=e.stop_time, stepSize=e.step_size)
    # the container runtime reserves value reference 0 for time
    md.modelVariables.append(ModelVariable(name="time", type="Real", causality="independent",
                                           variability="continuous", description="simulation time"))
    mappings: dict = {}
    e.outputs = expand_outputs(e.outputs, structure, mds)
    for ref in e.outputs + [h for h in e.headline if h not in e.outputs]:
        inst, v = ref.split(".", 1)
        src = var(inst, v)
        if src.causality != "output":       # a recorded input: expose its driver
            driver = next(c.src for c in structure.connections if c.dst == ref)
            inst, v = driver.split(".", 1)
            src = var(inst, v)
        mv = ModelVariable(name=ref, type="Real", causality="output", variability="continuous",
                           description=src.description)
        md.modelVariables.append(mv)
        mappings[mv] = [(comps[inst], src)]
    for c in structure.components:
        for pname, value in c.parameters.items():
            target = var(c.name, pname)
            mv = ModelVariable(name=f"{c.name}.{pname}", type="Real", causality="parameter", variability="fixed",
                               initial="exact", start=repr(float(value)), description=target.description)
            md.modelVariables.append(mv)
            mappings[mv] = [(comps[c.name], target)]
    from fmpy.model_description import Unknown
    for i, mv in enumerate(md.modelVariables):
        if mv.causality == "output":
            md.outputs.append(Unknown(index=i + 1, variable=mv, dependencies=[]))
            md.initialUnknowns.append(Unknown(index=i + 1, variable=mv))
    conns = []
    for c in structure.connections:
        si, sv = c.src.split(".", 1)
        di, dv = c.dst.split(".", 1)
        conns.append(Connection(startElement=comps[si], startConnectors=[var(si, sv)], endElement=comps[di],
                                endConnectors=[var(di, dv)]))
    config = Configuration(parallelDoStep=False, modelDescription=md, components=list(comps.values()),
                           connections=conns, variableMappings=mappings)
    out.mkdir(parents=True, exist_ok=True)
    target = out / f"{name}.fmu"
    unz = tmp / "unzip"
    unz.mkdir()
    built = tmp / "container.fmu"
    create_container_fmu(config, unz, built)
    _fix_types(built, target)
    return target


def _fix_types(src: Path, dst: Path) -> None:
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename.endswith("resources/container.json"):
                cfg = json.loads(data)
                for c in cfg["connections"]:
                    if c["variableType"] == "Real":
                        c["variableType"] = "Float64"
                data = json.dumps(cfg, indent=2).encode()
            zout.writestr(item, data)
