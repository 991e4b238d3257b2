"""Build every FMU of the project into ``fmus/`` (or ``--dest``).

    python build_fmus.py [--dest DIR] [NAME ...]

Each adapter in ``components/adapters/<NAME>.py`` is packaged by pythonfmu
together with the whole ``components`` package (physics core and parameter
files), so the FMU runs from any directory with only the project's
dependencies installed.  The generated modelDescription.xml is then completed
where pythonfmu 0.7 leaves gaps:

* ``unit``, ``min``, ``max`` on every Real and the matching UnitDefinitions;
* ModelStructure: Outputs with their true (empty) input dependencies and
  InitialUnknowns for the calculated outputs (pythonfmu writes neither, and
  ``fmpy validate`` rejects the FMU without the latter);
* get/set and serialisation of the FMU state are declared (the adapters save
  their internal physics state with the registered variables);
* on Linux a small C layer (components/native/fmi2_guard.c, compiled here with
  the system C compiler) sits in front of pythonfmu's library: a failing call
  returns fmi2Error instead of fmi2Fatal and the instance refuses further calls
  instead of corrupting the host process.
"""
from __future__ import annotations

import argparse
import importlib
import shutil
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

ROOT = Path(__file__).resolve().parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from components.adapters import FMU_NAMES  # noqa: E402

DEFAULT_DEST = ROOT / "fmus"

#: SI base-unit exponents of the units used by the FMUs (kg, m, s, A)
BASE_UNITS: dict[str, dict[str, int]] = {
    "Pa": dict(kg=1, m=-1, s=-2), "m": dict(m=1), "m/s": dict(m=1, s=-1), "m/s2": dict(m=1, s=-2),
    "m2": dict(m=2), "m3": dict(m=3), "m3/s": dict(m=3, s=-1), "m3/s2": dict(m=3, s=-2),
    "m3/(s.Pa)": dict(kg=-1, m=4, s=1), "N": dict(kg=1, m=1, s=-2), "N/m": dict(kg=1, s=-2),
    "N.s/m": dict(kg=1, s=-1), "N/V": {}, "kg": dict(kg=1), "kg/m3": dict(kg=1, m=-3), "s": dict(s=1),
    "V": dict(kg=1, m=2, s=-3, A=-1), "A": dict(A=1), "A/V": dict(kg=-1, m=-2, s=3, A=2),
    "rad": {}, "rad/s": dict(s=-1), "N.m": dict(kg=1, m=2, s=-2), "N.m.s/rad": dict(kg=1, m=2, s=-1),
    "N.m.s2/rad2": dict(kg=1, m=2), "N.m.s3/rad3": dict(kg=1, m=2, s=1), "kg.m2": dict(kg=1, m=2),
    "m3/rad": dict(m=3), "1": {}, "rad/s2": dict(s=-2), "rad/s3": dict(s=-3),
    "rad/s4": dict(s=-4), "Pa/s": dict(kg=1, m=-1, s=-3),
}


def _fmt(x: float) -> str:
    return f"{x:.16g}"


def complete_model_description(xml_bytes: bytes, table: dict[str, dict]) -> bytes:
    """Add units, limits, UnitDefinitions and ModelStructure dependencies."""
    root = ET.fromstring(xml_bytes)
    variables = root.find("ModelVariables")
    units_used: list[str] = []
    outputs: list[int] = []
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        info = table.get(name)
        real = sv.find("Real")
        if info is None or real is None:
            continue
        unit = info["unit"]
        if unit and "unit" not in unit and "^" not in unit:
            real.set("unit", unit)
            if unit not in units_used:
                units_used.append(unit)
        elif unit:
            # units with a parameter-dependent exponent (Pa^n) or generic ones stay in the description
            sv.set("description", f"{sv.get('description', '')} [{unit}]".strip())
        if info.get("min") is not None:
            real.set("min", _fmt(info["min"]))
        if info.get("max") is not None:
            real.set("max", _fmt(info["max"]))
        if info["causality"] == "output":
            outputs.append(index)

    if units_used:
        unit_defs = ET.Element("UnitDefinitions")
        for unit in units_used:
            u = ET.SubElement(unit_defs, "Unit", name=unit)
            exps = BASE_UNITS.get(unit)
            if exps is not None:
                ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
        # UnitDefinitions come right after CoSimulation/ModelExchange (FMI 2.0 schema order)
        children = list(root)
        pos = next(i for i, c in enumerate(children) if c.tag in ("CoSimulation", "ModelExchange")) + 1
        root.insert(pos, unit_defs)

    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    if outputs:
        out = ET.SubElement(structure, "Outputs")
        for i in outputs:
            # outputs are evaluated at the end of doStep from the FMU's state and the inputs
            # held during that step: no direct feedthrough from the current inputs
            ET.SubElement(out, "Unknown", index=str(i), dependencies="")
        init = ET.SubElement(structure, "InitialUnknowns")
        for i in outputs:
            ET.SubElement(init, "Unknown", index=str(i))
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


GUARD_SOURCE = ROOT / "components" / "native" / "fmi2_guard.c"
PYTHONFMU_LIB = "pythonfmu-export.so"


def compile_guard(workdir: Path) -> Path | None:
    """Compile the fmi2Error guard layer (components/native/fmi2_guard.c); None if no C compiler."""
    import fmpy

    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None or not sys.platform.startswith("linux"):
        return None
    out = workdir / "fmi2_guard.so"
    include = Path(fmpy.__file__).parent / "c-code"
    import subprocess

    proc = subprocess.run([cc, "-shared", "-fPIC", "-O2", "-o", str(out), str(GUARD_SOURCE), f"-I{include}", "-ldl"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        print(f"warning: could not compile the fmi2Error guard ({proc.stderr.strip()[:200]}); "
              f"FMUs keep pythonfmu's plain binary", file=sys.stderr)
        return None
    return out


def rewrite_fmu(fmu: Path, table: dict[str, dict], guard: Path | None = None) -> None:
    """Replace modelDescription.xml inside ``fmu`` by its completed version; insert the guard layer.

    With ``guard``, ``binaries/linux64/<id>.so`` becomes the guard and pythonfmu's
    library moves beside it as ``pythonfmu-export.so``.
    """
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = complete_model_description(data, table)
            if guard is not None and item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                zout.writestr("binaries/linux64/" + PYTHONFMU_LIB, data)
                zout.write(guard, item.filename)
                continue
            zout.writestr(item, data)
        if guard is not None:
            from components.adapters.base import GUARD_MARKER
            zout.writestr(f"resources/{GUARD_MARKER}", "fmi2_guard.c is in front of pythonfmu's library\n")
    tmp.replace(fmu)


def build_one(name: str, dest: Path, guard: Path | None = None) -> Path:
    """Build ``dest/<name>.fmu`` from ``components/adapters/<name>.py``."""
    from pythonfmu.builder import FmuBuilder

    script = ROOT / "components" / "adapters" / f"{name}.py"
    if not script.exists():
        raise SystemExit(f"unknown FMU {name!r}; valid: {', '.join(FMU_NAMES)}")
    module = importlib.import_module(f"components.adapters.{name}")
    table = getattr(module, name).variable_table()
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hydroservo_build_") as tmp:
        # copy the package without caches so the FMU carries only sources and data
        pkg = Path(tmp) / "components"
        shutil.copytree(ROOT / "components", pkg, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        fmu = FmuBuilder.build_FMU(script, dest=dest, project_files=[pkg],
                                   canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    fmu = Path(fmu)
    rewrite_fmu(fmu, table, guard)
    return fmu


def variables_markdown() -> str:
    """Markdown tables of every FMU's inputs and outputs (the README section is generated from this)."""
    lines = []
    for name in FMU_NAMES:
        cls = getattr(importlib.import_module(f"components.adapters.{name}"), name)
        lines += [f"**{name}** -- {cls.description}", "", "| variable | causality | unit | description |",
                  "|---|---|---|---|"]
        for kind, group in (("input", cls.INPUTS), ("output", cls.OUTPUTS)):
            for v in group:
                lines.append(f"| `{v.name}` | {kind} | {v.unit or '-'} | {v.description} |")
        lines += ["", f"Parameters: {', '.join('`' + p.name + '`' for p in cls.PARAMETERS)} "
                      f"(units, limits and defaults in modelDescription.xml and `components/params/`).", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"FMUs to build (default: all of {', '.join(FMU_NAMES)})")
    parser.add_argument("--dest", type=Path, default=DEFAULT_DEST, help="output folder (default: fmus/)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.add_argument("--markdown", action="store_true", help="print the FMUs' variable tables (README) and exit")
    args = parser.parse_args(argv)
    if args.markdown:
        print(variables_markdown())
        return 0
    with tempfile.TemporaryDirectory(prefix="hydroservo_guard_") as tmp:
        guard = compile_guard(Path(tmp))
        for name in args.names or FMU_NAMES:
            fmu = build_one(name, args.dest, guard)
            if not args.quiet:
                print(f"built {fmu}" + ("" if guard else " (without the fmi2Error guard)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
