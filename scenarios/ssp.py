"""Read and write the system structure in the SSP 1.0 standard (SystemStructure.ssd).

Components are ``ssd:Component`` elements whose ``source`` is
``resources/<FMU>.fmu`` (an export: ``resources/<instance>_<FMU>.fmu``, one file name per component,
see :func:`fmu_name`); their parameter values are inline
``ssd:ParameterBindings`` (``ssv:ParameterSet``); connections are
``ssd:Connection`` elements.  The files validate against the SSP schema that
FMPy ships (:func:`validate`).
"""
from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree as ET

from .model import ComponentSpec, Connection, ScenarioError, SystemStructure

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
for _p, _u in NS.items():
    ET.register_namespace(_p, _u)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def read_ssd(path: Path | str) -> SystemStructure:
    """Parse a SystemStructure.ssd file into a :class:`SystemStructure`."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ScenarioError(f"cannot read system structure {path}: {exc}") from None
    system = root.find("ssd:System", NS)
    if system is None:
        raise ScenarioError(f"{path}: no ssd:System element")
    components = []
    for comp in system.findall("ssd:Elements/ssd:Component", NS):
        source = comp.get("source", "")
        fmu = fmu_name(comp.get("name", ""), source)
        params: dict[str, float] = {}
        for p in comp.findall("ssd:ParameterBindings/ssd:ParameterBinding/ssd:ParameterValues/"
                              "ssv:ParameterSet/ssv:Parameters/ssv:Parameter", NS):
            real = p.find("ssv:Real", NS)
            if real is not None:
                params[p.get("name")] = float(real.get("value"))
        components.append(ComponentSpec(comp.get("name"), fmu, params, source))
    connections = [Connection(f"{c.get('startElement')}.{c.get('startConnector')}",
                              f"{c.get('endElement')}.{c.get('endConnector')}")
                   for c in system.findall("ssd:Connections/ssd:Connection", NS)]
    desc = system.get("description", "")
    return SystemStructure(root.get("name", path.stem), components, connections, desc)


def export_source(instance: str, fmu: str) -> str:
    """Where an exported package keeps the FMU file of component ``instance``: ``resources/<instance>_<FMU>.fmu``,
    a file name of its own (an importer that extracts every FMU by its file name into one folder must not
    overwrite one component's copy with another's, e.g. two SignalSources)."""
    return f"resources/{instance}_{fmu}.fmu"


def fmu_name(instance: str, source: str) -> str:
    """The FMU of a component from its ``source``: the file name without ``.fmu``, and without the
    ``<instance>_`` prefix of an exported package's file (:func:`export_source`)."""
    stem = Path(source).stem
    prefix = f"{instance}_"
    return stem[len(prefix):] if instance and stem.startswith(prefix) and len(stem) > len(prefix) else stem


#: name of the one parameter set that every binding of an exported system belongs to
PARAMETER_SET = "scenario"


def write_ssd(structure: SystemStructure, path: Path | str, connectors: dict[str, dict[str, tuple[str, str]]],
              start_time: float | None = None, stop_time: float | None = None,
              sources: dict[str, str] | None = None,
              descriptions: dict[tuple[str, str], str] | None = None) -> None:
    """Write ``structure`` as SystemStructure.ssd.

    ``connectors`` maps instance -> {variable: (kind, unit)} for the connectors
    to declare (kind: input, output or parameter); ``sources`` maps instance -> FMU path
    in the package (default ``resources/<FMU>.fmu``).  Every parameter binding belongs to
    the parameter set :data:`PARAMETER_SET`.  ``descriptions`` maps ``(src, dst)`` of a connection to its
    ``description`` attribute (a circuit names the port connection each variable connection belongs to).
    """
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=structure.name)
    system = ET.SubElement(root, _q("ssd", "System"), name=structure.name)
    if structure.description:
        system.set("description", structure.description)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp in structure.components:
        source = (sources or {}).get(comp.name, f"resources/{comp.fmu}.fmu")
        el = ET.SubElement(elements, _q("ssd", "Component"), name=comp.name,
                           type="application/x-fmu-sharedlibrary", source=source)
        conns = connectors.get(comp.name, {})
        if conns:
            ce = ET.SubElement(el, _q("ssd", "Connectors"))
            for var, (kind, unit) in conns.items():
                c = ET.SubElement(ce, _q("ssd", "Connector"), name=var, kind=kind)
                r = ET.SubElement(c, _q("ssc", "Real"))
                if unit:
                    r.set("unit", unit)
        if comp.parameters:
            pb = ET.SubElement(ET.SubElement(el, _q("ssd", "ParameterBindings")), _q("ssd", "ParameterBinding"))
            pv = ET.SubElement(pb, _q("ssd", "ParameterValues"))
            ps = ET.SubElement(pv, _q("ssv", "ParameterSet"), version="1.0", name=PARAMETER_SET)
            params = ET.SubElement(ps, _q("ssv", "Parameters"))
            for name, value in comp.parameters.items():
                p = ET.SubElement(params, _q("ssv", "Parameter"), name=name)
                ET.SubElement(p, _q("ssv", "Real"), value=f"{float(value):.17g}")
    if structure.connections:
        cs = ET.SubElement(system, _q("ssd", "Connections"))
        for c in structure.connections:
            si, sv = c.src.split(".", 1)
            di, dv = c.dst.split(".", 1)
            el = ET.SubElement(cs, _q("ssd", "Connection"), startElement=si, startConnector=sv,
                               endElement=di, endConnector=dv)
            text = (descriptions or {}).get((c.src, c.dst))
            if text:
                el.set("description", text)
    if start_time is not None or stop_time is not None:
        de = ET.SubElement(root, _q("ssd", "DefaultExperiment"))
        if start_time is not None:
            de.set("startTime", f"{start_time:.17g}")
        if stop_time is not None:
            de.set("stopTime", f"{stop_time:.17g}")
    ET.indent(root)
    Path(path).write_bytes(b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8"))


def validate(path: Path | str) -> list[str]:
    """Problems of an SSD file against the SSP 1.0 schema shipped with FMPy (empty list: valid)."""
    import os

    import fmpy.ssp.ssd as fssd
    from lxml import etree

    schema_dir = os.path.join(os.path.dirname(fssd.__file__), "schema")
    schema = etree.XMLSchema(file=os.path.join(schema_dir, "SystemStructureDescription.xsd"))
    tree = etree.parse(str(path))
    if schema.validate(tree):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]
