"""Build every FMU of the project into ``fmus/`` (or ``--dest``).

    python build_fmus.py [--dest DIR] [--fmi 2|3] [NAME ...]

builds FMI 2.0 FMUs into ``fmus/`` and FMI 3.0 FMUs into ``fmus/fmi3/`` (``--fmi`` one edition only).

Each adapter in ``components/adapters/<NAME>.py`` is packaged by pythonfmu
together with the whole ``components`` package (physics core and parameter
files) and pythonfmu's runtime, bundled as ``resources/hydroservo_<hash>/``
(the hash of their content) and entered through a generated script of the same
unique name: the FMU runs from any directory with only numpy and scipy
installed, and runs its own code whatever the host process has imported.  The generated modelDescription.xml is then completed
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
#: where ``--docs`` writes the FMU reference pages
DOCS_DEST = ROOT / "docs" / "fmus"
#: the FMI 3.0 edition goes into this folder of the destination
FMI3_SUBDIR = "fmi3"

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


def _annotate(typed: ET.Element, described: ET.Element, info: dict, units_used: list[str]) -> None:
    """Write unit, min and max of one variable on ``typed`` (FMI 2.0: the ``Real`` element; FMI 3.0: the
    ``Float64`` element itself) and collect its unit in ``units_used``; a unit with a parameter-dependent
    exponent (Pa^n) or a generic one goes into ``described``'s description instead."""
    unit = info["unit"]
    if unit and "unit" not in unit and "^" not in unit:
        typed.set("unit", unit)
        if unit not in units_used:
            units_used.append(unit)
    elif unit:
        described.set("description", f"{described.get('description', '')} [{unit}]".strip())
    if info.get("min") is not None:
        typed.set("min", _fmt(info["min"]))
    if info.get("max") is not None:
        typed.set("max", _fmt(info["max"]))


def complete_model_description(xml_bytes: bytes, table: dict[str, dict]) -> bytes:
    """Add units, limits, UnitDefinitions and ModelStructure dependencies (FMI 2.0 or 3.0)."""
    root = ET.fromstring(xml_bytes)
    if root.get("fmiVersion", "").startswith("3"):
        return _complete_fmi3(root, table)
    variables = root.find("ModelVariables")
    units_used: list[str] = []
    outputs: list[int] = []
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        name = sv.get("name")
        info = table.get(name)
        real = sv.find("Real")
        if info is None or real is None:
            continue
        _annotate(real, sv, info, units_used)
        if info["causality"] == "output":
            outputs.append(index)

    if units_used:
        unit_defs = _unit_definitions(units_used)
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


def _unit_definitions(units_used: list[str]) -> ET.Element:
    unit_defs = ET.Element("UnitDefinitions")
    for unit in units_used:
        u = ET.SubElement(unit_defs, "Unit", name=unit)
        exps = BASE_UNITS.get(unit)
        if exps is not None:
            ET.SubElement(u, "BaseUnit", {k: str(v) for k, v in exps.items()})
    return unit_defs


def _complete_fmi3(root: ET.Element, table: dict[str, dict]) -> bytes:
    """The FMI 3.0 version of :func:`complete_model_description`: the same table, written on Float64
    variables; outputs without direct feedthrough (``dependencies=""``); the state capabilities declared."""
    units_used: list[str] = []
    outputs: list[str] = []
    for var in root.find("ModelVariables"):
        info = table.get(var.get("name"))
        if info is None or var.tag != "Float64":
            continue
        _annotate(var, var, info, units_used)
        if info["causality"] == "output":
            outputs.append(var.get("valueReference"))
    cosim = root.find("CoSimulation")
    for option in ("canGetAndSetFMUState", "canSerializeFMUState", "canHandleVariableCommunicationStepSize"):
        cosim.set(option, "true")
    for old in root.findall("UnitDefinitions"):
        root.remove(old)
    if units_used:
        children = list(root)
        pos = next(i for i, c in enumerate(children) if c.tag in ("CoSimulation", "ModelExchange")) + 1
        root.insert(pos, _unit_definitions(units_used))
    structure = root.find("ModelStructure")
    for child in list(structure):
        structure.remove(child)
    for vr in outputs:
        # outputs are evaluated at the end of doStep from the FMU's state and the inputs held during
        # that step: no direct feedthrough from the current inputs
        ET.SubElement(structure, "Output", valueReference=vr, dependencies="")
    for vr in outputs:
        ET.SubElement(structure, "InitialUnknown", valueReference=vr)
    ET.indent(root)
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="utf-8")


GUARD_SOURCE = ROOT / "components" / "native" / "fmi2_guard.c"
GUARD3_SOURCE = ROOT / "components" / "native" / "fmi3_guard.c"
GUARD_COMMON = ROOT / "components" / "native" / "guard_common.h"
PYTHONFMU_LIB = "pythonfmu-export.so"
PYTHONFMU3_LIB = "pythonfmu3-export.so"


#: what the guard's variable table calls each causality (guard_common.h: VK_*)
GUARD_KINDS = {"parameter": 1, "input": 2, "output": 3, "independent": 4, "local": 5, "calculatedParameter": 5}
#: -Bsymbolic: the guard's references to its own symbols never bind to another library's (a host that loads
#: FMUs with RTLD_GLOBAL, as JNA does, would otherwise give one guard another's functions and data)
GUARD_CFLAGS = ("-shared", "-fPIC", "-O2", "-Wall", "-Wextra", "-Werror", "-Wl,-Bsymbolic")


KERNELS_SOURCE = ROOT / "components" / "native" / "kernels.c"
#: the kernels give the Python forms' floats to the bit: IEEE arithmetic as written, no fused multiply-adds.
#: -O3 vectorises loops over independent entries (the 6x6 products of the cylinder's exponential) without
#: reordering any entry's own operations (no -ffast-math): the cylinder's step 0.75 of its time at -O2
KERNEL_CFLAGS = ("-shared", "-fPIC", "-O3", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-fno-fast-math")


def compile_kernels(out: Path) -> Path | None:
    """Compile components/native/kernels.c into ``out`` (the adapters' compiled physics kernels); None where
    there is no C compiler (the adapters then step the Python forms).  GuardBuildError if it fails."""
    import subprocess

    cc = find_compiler()
    if cc is None:
        return None
    proc = subprocess.run([cc, *KERNEL_CFLAGS, "-o", str(out), str(KERNELS_SOURCE), "-lm"], capture_output=True,
                          text=True)
    if proc.returncode != 0:
        raise GuardBuildError(f"compiling {KERNELS_SOURCE.name} failed: {proc.stderr.strip()[:2000]}")
    return out


class GuardBuildError(RuntimeError):
    """The C guard layer could not be compiled (and ``--unguarded`` was not given)."""


def find_compiler() -> str | None:
    """The system C compiler, or None (then the FMUs can only be built with ``--unguarded``)."""
    return (shutil.which("cc") or shutil.which("gcc")) if sys.platform.startswith("linux") else None


def build_libpython() -> str:
    """Path of the libpython this build runs with (tried first by a C host's FMU), or '' if static."""
    import sysconfig

    libdir, soname = sysconfig.get_config_var("LIBDIR"), sysconfig.get_config_var("INSTSONAME")
    if not sysconfig.get_config_var("Py_ENABLE_SHARED") or not libdir or not soname:
        return ""
    path = Path(libdir) / soname
    return str(path) if path.exists() else ""


def c_string(text: str) -> str:
    """``text`` as a C string literal (every byte outside printable ASCII, quotes and backslashes escaped)."""
    return '"' + "".join(chr(b) if 32 <= b < 127 and chr(b) not in '"\\?' else f"\\{b:03o}"
                         for b in text.encode("utf-8")) + '"'


def guard_header(model_description: bytes, pythonfmu_lib: bytes, fmi: int) -> tuple[str, str]:
    """The per-FMU header of the guard (variable kinds by value reference, SONAME, build libpython)
    and its SONAME: the hash of everything the compiled guard is made of, so that two copies of one FMU
    build share one core in a process and two different builds never do."""
    import hashlib

    root = ET.fromstring(model_description)
    kinds: dict[int, int] = {}
    names: dict[int, tuple[str, str]] = {}     # value reference -> (name, unit), for the guard's messages
    for var in root.iter("ScalarVariable" if fmi == 2 else "Float64"):
        real = var.find("Real") if fmi == 2 else var
        names[int(var.get("valueReference"))] = (var.get("name", ""), (real.get("unit", "") if real is not None
                                                                       else ""))
        causality = var.get("causality", "local")
        tunable = causality == "parameter" and var.get("variability") == "tunable"   # settable like an input
        kinds[int(var.get("valueReference"))] = GUARD_KINDS["input"] if tunable else GUARD_KINDS.get(causality, 5)
    others = [v for v in root.find("ModelVariables") if v.tag not in ("ScalarVariable", "Float64")] if fmi == 3 else []
    others += [v for v in root.iter("ScalarVariable") if v.find("Real") is None] if fmi == 2 else []
    if others:   # the guard answers typed calls of other types itself: every variable must be Real/Float64
        raise GuardBuildError(f"the guard supports Real/Float64 variables only, not {others[0].get('name')}")
    if kinds and max(kinds) > 100_000:
        raise GuardBuildError(f"value reference {max(kinds)} is too large for the guard's variable table")
    table = [kinds.get(vr, 0) for vr in range(max(kinds) + 1)] if kinds else [0]
    labels = [names.get(vr, ("", "")) for vr in range(len(table))]
    body = (f'#define HS_VAR_KINDS {{{", ".join(map(str, table))}}}\n'
            f'#define HS_VAR_NAMES {{{", ".join(c_string(n) for n, _ in labels)}}}\n'
            f'#define HS_VAR_UNITS {{{", ".join(c_string(u) for _, u in labels)}}}\n'
            f'#define HS_BUILD_LIBPYTHON {c_string(build_libpython())}\n')
    source = GUARD3_SOURCE if fmi == 3 else GUARD_SOURCE
    digest = hashlib.sha256()
    for part in (body.encode(), source.read_bytes(), GUARD_COMMON.read_bytes(), pythonfmu_lib,
                 " ".join(GUARD_CFLAGS).encode()):
        digest.update(part + b"\0")
    soname = f"libhydroservo_fmi{fmi}_guard_{digest.hexdigest()[:16]}.so"
    return f'#define HS_SONAME "{soname}"\n' + body, soname


def compile_guard(workdir: Path, model_description: bytes, pythonfmu_lib: bytes, fmi: int = 2) -> Path:
    """Compile the guard layer (components/native/fmi<fmi>_guard.c) for one FMU; GuardBuildError if the
    compiler is missing or fails (warnings are errors)."""
    import subprocess

    import fmpy

    cc = find_compiler()
    if cc is None:
        raise GuardBuildError("no C compiler (cc or gcc) on a Linux machine")
    header, soname = guard_header(model_description, pythonfmu_lib, fmi)
    workdir.mkdir(parents=True, exist_ok=True)
    header_file = workdir / f"{soname}.h"
    header_file.write_text(header)
    out = workdir / soname
    include = Path(fmpy.__file__).parent / "c-code"
    source = GUARD3_SOURCE if fmi == 3 else GUARD_SOURCE
    proc = subprocess.run([cc, *GUARD_CFLAGS, "-include", str(header_file), f"-Wl,-soname,{soname}", "-o", str(out),
                           str(source), f"-I{include}", f"-I{source.parent}", "-ldl", "-lpthread"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise GuardBuildError(f"compiling {source.name} failed: {proc.stderr.strip()[:2000]}")
    return out


#: pythonfmu's runtime modules (relative imports only), bundled inside the package under ``_pythonfmu``
PYTHONFMU_RUNTIME = ("enums.py", "fmi2slave.py", "variables.py", "logmsg.py", "default_experiment.py", "_version.py")
PYTHONFMU_RUNTIME_INIT = (
    '"""pythonfmu\'s runtime, bundled with this FMU build so that it runs whatever pythonfmu the host has."""\n'
    "from .enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability\n"
    "from .fmi2slave import Fmi2Slave\n"
    "from .variables import Boolean, Integer, Real, String\n")

#: pythonfmu3's runtime modules, bundled inside an FMI 3.0 build's package under ``_pythonfmu3``
PYTHONFMU3_RUNTIME = ("enums.py", "fmi3slave.py", "variables.py", "variable_types.py", "unit.py", "logmsg.py",
                      "default_experiment.py", "cosimulation.py", "modelexchange.py", "_version.py")
PYTHONFMU3_RUNTIME_INIT = (
    '"""pythonfmu3\'s runtime, bundled with this FMU build so that it runs whatever pythonfmu3 the host has."""\n'
    "from .enums import Fmi3Causality, Fmi3Initial, Fmi3Status, Fmi3Variability\n"
    "from .fmi3slave import Fmi3Slave, Fmi3StepResult\n"
    "from .variables import Float64\n")

BOOTSTRAP3 = '''"""Entry point of the HydroServo FMI 3.0 FMU {name} (generated by build_fmus.py).

pythonfmu3 imports this file by its name, which is unique to this build, and takes the class below; it
comes from the FMU's own copy of the project's code (package ``{package}`` in this resources folder, named
by the hash of its content, with the FMI 3.0 marker that makes the adapters derive from the bundled
pythonfmu3 runtime).  Every adapter of the package is imported here, so a host may delete the extraction
folder after the first instantiation.

This file never fails to import: pythonfmu3 0.3.4 crashes its host when it does (it releases an
uninitialised pointer), so a failure (numpy or scipy missing in the host's Python, a damaged FMU)
becomes a class whose instantiation fails with the reason, which the host gets as a failed
fmi3InstantiateCoSimulation and a log message.
"""
try:
    import importlib as _importlib

    from {package}.adapters import FMU_NAMES as _FMU_NAMES

    for _fmu in _FMU_NAMES:
        _importlib.import_module("{package}.adapters." + _fmu)

    from {package}.adapters.{name} import {name} as Fmi3Slave
except Exception as _exc:  # noqa: BLE001 -- reported at instantiation
    _WHY = f"{{type(_exc).__name__}}: {{_exc}}"

    class Fmi3Slave:
        def __init__(self, **kwargs):
            import sys
            if sys.path and sys.path[0] == kwargs.get("resources"):    # pythonfmu3 put it there
                del sys.path[0]
            raise ImportError("the FMU's Python code cannot be imported in this process: " + _WHY)


class {name}(Fmi3Slave):
    pass
'''

BOOTSTRAP = '''"""Entry point of the HydroServo FMU {name} (generated by build_fmus.py).

pythonfmu imports this file by its name, which is unique to this build, and the class comes from
the FMU's own copy of the project's code: package ``{package}`` in this resources folder, named
by the hash of its content.  Whatever else the host process has imported (the installed
``components``, another build of this FMU, another pythonfmu), this FMU runs only its own code
and data, and it reads no file after its first instantiation: every adapter of the package is
imported here, so a host may delete the extraction folder (``fmpy.simulate_fmu`` does).
"""
import importlib as _importlib

from {package}.adapters import FMU_NAMES as _FMU_NAMES

for _fmu in _FMU_NAMES:
    _importlib.import_module("{package}.adapters." + _fmu)

from {package}.adapters.{name} import {name} as Fmi2Slave  # noqa: E402

try:
    {name} = _FMU_CLASS  # pythonfmu evaluates this file again to find the class: reuse it
except NameError:
    class {name}(Fmi2Slave):
        pass
    _FMU_CLASS = {name}
else:
    # That second evaluation, in pythonfmu 0.7's findClass, ends with a Py_DECREF of this module's
    # dictionary, a borrowed reference: give it the reference it takes, or the dictionary is freed
    # after a few instantiations.  It also follows pythonfmu's insertion of the resources folder in
    # front of sys.path, which it never undoes: take that out (no growth, no stale folders).
    import ctypes as _ctypes
    import os as _os
    import sys as _sys

    _ctypes.pythonapi.Py_IncRef(_ctypes.py_object(globals()))
    try:
        with open(_os.path.join(_sys.path[0], "slavemodule.txt")) as _fh:
            if _fh.read().strip() == __name__:
                del _sys.path[0]
    except (OSError, IndexError):
        pass
'''


def pythonfmu_runtime() -> dict[str, bytes]:
    """pythonfmu's runtime files as they go into the FMU: ``{path inside the package: content}``."""
    import pythonfmu

    files = {f"_pythonfmu/{m}": (Path(pythonfmu.__file__).parent / m).read_bytes() for m in PYTHONFMU_RUNTIME}
    files["_pythonfmu/__init__.py"] = PYTHONFMU_RUNTIME_INIT.encode()
    return files


def pythonfmu3_runtime() -> dict[str, bytes]:
    """pythonfmu3's runtime files as they go into an FMI 3.0 build's package."""
    import pythonfmu3

    folder = Path(pythonfmu3.__file__).parent
    files = {f"_pythonfmu3/{m}": (folder / m).read_bytes() for m in PYTHONFMU3_RUNTIME}
    files["_pythonfmu3/__init__.py"] = PYTHONFMU3_RUNTIME_INIT.encode()
    return files


def bundle_package(workdir: Path, guarded: bool, fmi: int = 2) -> tuple[str, Path]:
    """Copy ``components`` (sources, parameter files) into ``workdir/hydroservo_<hash>``.

    The hash is the SHA-256 of the package's content together with pythonfmu's runtime
    (added to the FMU by :func:`rewrite_fmu`; the build itself uses the installed pythonfmu),
    so two builds load under the same name exactly when their code and data are identical.
    Returns (name, folder).
    """
    import hashlib

    from components.adapters.base import FMI3_MARKER, GUARD_MARKER

    staging = workdir / f"package{fmi}"
    shutil.copytree(ROOT / "components", staging, ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "native"))
    if guarded:
        (staging / GUARD_MARKER).write_text(f"fmi{fmi}_guard.c is in front of pythonfmu's library\n")
        from components.adapters.kernels import KERNELS_FILE

        compile_kernels(staging / KERNELS_FILE)   # beside the markers: the package root
    if fmi == 3:
        (staging / FMI3_MARKER).write_text("FMI 3.0 build: the adapters derive from _pythonfmu3\n")
    files = {p.relative_to(staging).as_posix(): p.read_bytes() for p in staging.rglob("*") if p.is_file()}
    files.update(pythonfmu3_runtime() if fmi == 3 else pythonfmu_runtime())
    digest = hashlib.sha256()
    for rel in sorted(files):
        digest.update(rel.encode() + b"\0" + files[rel] + b"\0")
    name = f"hydroservo_{digest.hexdigest()[:16]}"
    folder = workdir / name
    staging.rename(folder)
    return name, folder


def bytecode_entry(name: str, source: bytes) -> tuple[str, bytes]:
    """The zip entry of ``name``'s bytecode for the building Python: ``__pycache__/<stem>.<tag>.pyc`` beside it,
    checked against the source's hash (PEP 552), so that it is used whatever modification time the host's
    extraction gives the files, and a changed source is compiled anew.  An FMU's package is extracted afresh
    by most hosts, and a fresh worker compiled it from source (57 ms of its first run; none where bytecode
    is not written, PYTHONDONTWRITEBYTECODE); another Python version ignores the file."""
    import importlib.util
    from importlib._bootstrap_external import _code_to_hash_pyc

    folder, stem = name.rsplit("/", 1)
    code = compile(source, name, "exec", dont_inherit=True)
    pyc = _code_to_hash_pyc(code, importlib.util.source_hash(source), checked=True)
    cached = Path(importlib.util.cache_from_source(stem)).name
    return f"{folder}/__pycache__/{cached}", bytes(pyc)


def rewrite_fmu(fmu: Path, table: dict[str, dict], guarded: bool = True, package: str = "") -> None:
    """Replace modelDescription.xml inside ``fmu`` by its completed version; insert the guard layer.

    With ``guarded``, ``binaries/linux64/<id>.so`` becomes the guard (compiled here for this FMU: its
    variable table and GUID are built in) and pythonfmu's library moves beside it as ``pythonfmu-export.so``.  The copy of pythonfmu that
    pythonfmu's builder puts in ``resources/pythonfmu`` is dropped: the FMU uses its runtime
    inside its own package (``resources/<package>/_pythonfmu``), so no top-level module name is
    shared with the host.
    """
    tmp = fmu.with_suffix(".tmp")
    with zipfile.ZipFile(fmu) as zin, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        fmi3 = b'fmiVersion="3.0"' in zin.read("modelDescription.xml")
        platform, lib = ("binaries/x86_64-linux/", PYTHONFMU3_LIB) if fmi3 else ("binaries/linux64/", PYTHONFMU_LIB)
        description = complete_model_description(zin.read("modelDescription.xml"), table)
        guard = None
        if guarded:
            binary = next(i.filename for i in zin.infolist()
                          if i.filename.startswith(platform) and i.filename.endswith(".so"))
            guard = compile_guard(Path(tempfile.mkdtemp(prefix="hydroservo_guard_")), description, zin.read(binary), 3 if fmi3 else 2)
        for item in zin.infolist():
            # pythonfmu's copies of its runtime (the FMU uses the one in its package), and pythonfmu3's C++
            # sources: without a buildDescription they build nothing, and they are not what binaries/ runs
            if item.filename.startswith(("resources/pythonfmu/", "resources/pythonfmu3/", "sources/")):
                continue
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = description
            if guard is not None and item.filename.startswith(platform) and item.filename.endswith(".so"):
                zout.writestr(platform + lib, data)
                zout.write(guard, item.filename)
                continue
            zout.writestr(item, data)
            if package and item.filename.startswith(f"resources/{package}/") and item.filename.endswith(".py"):
                zout.writestr(*bytecode_entry(item.filename, data))
        if fmu.stem in FMU_NAMES:   # the FMU's documentation entry point (FMI 2.0 and 3.0): its reference page
            from components.adapters.reference import page, to_html

            zout.writestr("documentation/index.html", to_html(page(fmu.stem), fmu.stem))
        if package:
            for rel, data in (pythonfmu3_runtime() if fmi3 else pythonfmu_runtime()).items():
                zout.writestr(f"resources/{package}/{rel}", data)
                if rel.endswith(".py"):
                    zout.writestr(*bytecode_entry(f"resources/{package}/{rel}", data))
    tmp.replace(fmu)
    if guard is not None:
        shutil.rmtree(guard.parent, ignore_errors=True)


def build_one(name: str, dest: Path, guarded: bool = True, package: tuple[str, Path] | None = None,
              fmi: int = 2) -> Path:
    """Build ``dest/<name>.fmu`` (FMI ``fmi``: 2 or 3) from ``components/adapters/<name>.py``.

    ``package`` is the bundled code from :func:`bundle_package` (made here when not given).  Both
    editions come from the same adapter and the same variable table.
    """
    script = ROOT / "components" / "adapters" / f"{name}.py"
    if not script.exists():
        raise SystemExit(f"unknown FMU {name!r}; valid: {', '.join(FMU_NAMES)}")
    module = importlib.import_module(f"components.adapters.{name}")
    table = getattr(module, name).variable_table()
    if fmi == 3:
        from pythonfmu3.builder import FmuBuilder
        table[getattr(module, name).independent_name()] = dict(unit="s", min=None, max=None, causality="independent")
        options = dict(canGetAndSetFMUState=True, canSerializeFMUState=True)
    else:
        from pythonfmu.builder import FmuBuilder
        options = dict(canGetAndSetFMUstate=True, canSerializeFMUstate=True)
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="hydroservo_build_") as tmp:
        package_name, package_dir = package or bundle_package(Path(tmp), guarded, fmi)
        # beside the package: pythonfmu's builder imports the script from its folder
        entry = package_dir.parent / f"{package_name}_{name}.py"
        entry.write_text((BOOTSTRAP3 if fmi == 3 else BOOTSTRAP).format(name=name, package=package_name))
        fmu = FmuBuilder.build_FMU(entry, dest=dest, project_files=[package_dir], **options)
        if str(entry.parent) in sys.path:   # pythonfmu's builder leaves the script folder in sys.path
            sys.path.remove(str(entry.parent))
    fmu = Path(fmu)
    rewrite_fmu(fmu, table, guarded, package_name)
    return fmu


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("names", nargs="*", help=f"FMUs to build (default: all of {', '.join(FMU_NAMES)})")
    parser.add_argument("--dest", type=Path, default=DEFAULT_DEST, help="output folder (default: fmus/)")
    parser.add_argument("--fmi", type=int, choices=(2, 3), help="build one edition only: FMI 2.0 into DEST, "
                        f"FMI 3.0 into DEST/{FMI3_SUBDIR} (default: both)")
    parser.add_argument("--quiet", action="store_true", help="print nothing on success")
    parser.add_argument("--docs", nargs="?", const=DOCS_DEST, type=Path, metavar="DIR",
                        help=f"write the FMU reference pages (default {DOCS_DEST.relative_to(ROOT)}/) and exit")
    parser.add_argument("--unguarded", action="store_true",
                        help="build without the C guard layer (no C compiler): the FMUs then carry pythonfmu's plain "
                             "binary, whose exceptions are fatal and can crash a host (see docs); without this option "
                             "a missing compiler fails the build")
    args = parser.parse_args(argv)
    if args.docs:
        from components.adapters.reference import pages

        args.docs.mkdir(parents=True, exist_ok=True)
        for file, text in pages().items():
            (args.docs / file).write_text(text, encoding="utf-8")
            if not args.quiet:
                print(f"wrote {args.docs / file}")
        return 0
    for fmi in (args.fmi,) if args.fmi else (2, 3):
        dest = args.dest if fmi == 2 else args.dest / FMI3_SUBDIR
        guarded = not args.unguarded
        if guarded and find_compiler() is None:
            print("error: no C compiler (cc or gcc) to build the guard layer; install one (Debian: apt-get install "
                  "gcc) or pass --unguarded for FMUs without it (their errors are fatal and can crash a host)",
                  file=sys.stderr)
            return 2
        with tempfile.TemporaryDirectory(prefix=f"hydroservo_package{fmi}_") as tmp:
            package = bundle_package(Path(tmp), guarded, fmi)
            for name in args.names or FMU_NAMES:
                try:
                    fmu = build_one(name, dest, guarded, package, fmi)
                except GuardBuildError as exc:
                    print(f"error: {name} (FMI {fmi}.0): {exc}", file=sys.stderr)
                    return 2
                if not args.quiet:
                    print(f"built {fmu}" + ("" if guarded else f" (without the fmi{fmi}Error guard)"))
            forget_package(package[0])
    return 0


def forget_package(package_name: str) -> None:
    """Take the bundled package that pythonfmu's builder imported from the staging folder (and the entry
    scripts) out of ``sys.modules``.  Left there, an FMU of this build instantiated later in the same process
    would import that copy instead of its own extraction: the staging folder is gone by then, and with it the
    compiled kernels and native steps (every step would run the Python forms)."""
    for module in [m for m in sys.modules if m == package_name or m.startswith((package_name + ".", package_name + "_"))]:
        del sys.modules[module]


if __name__ == "__main__":
    raise SystemExit(main())
