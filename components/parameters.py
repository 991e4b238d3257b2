"""Parameters as data: specifications, validation and the per-paper parameter files.

Every component declares its parameters as a tuple of :class:`ParamSpec`
(name, SI unit, limits, one line of description).  The *values* live in one
TOML file per paper (``components/params/<paper>.toml``), each entry with its
unit and its source (table, equation, or "assumed" with the reason).  Loading
checks that the unit written in the file is the unit the code expects, so a
value in bar or mm cannot slip in.

All quantities are SI inside the code; conversion to bar/mm happens only in
plots and reports.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Mapping

PARAM_DIR = Path(__file__).resolve().parent / "params"


def _read_param_files() -> dict[str, bytes]:
    """Every parameter file, read once at import: inside an FMU the extraction folder may be deleted
    after instantiation (``fmpy.simulate_fmu`` does that), so nothing may be read from it later."""
    return {path.stem: path.read_bytes() for path in sorted(PARAM_DIR.glob("*.toml"))}


_PARAM_FILES: dict[str, bytes] = _read_param_files()
_PARSED: dict[str, dict] = {}


def reload_parameter_files() -> None:
    """Read the parameter files again (after a program rewrote one, e.g. ``calibrate --write``)."""
    _PARAM_FILES.clear()
    _PARAM_FILES.update(_read_param_files())
    _PARSED.clear()


class ParameterError(ValueError):
    """A parameter value is missing, malformed or outside its physical range."""


@dataclass(frozen=True)
class ParamSpec:
    """Specification of one scalar parameter.

    Attributes
    ----------
    name : str
        Identifier used in code, parameter files, FMU variables and ``--set``.
    unit : str
        SI unit (FMI unit string), ``"1"`` for dimensionless.
    description : str
        One line.
    minimum, maximum : float or None
        Limits; ``None`` means unbounded.
    strict_min : bool
        If true the value must be strictly greater than ``minimum``.
    """

    name: str
    unit: str
    description: str
    minimum: float | None = None
    maximum: float | None = None
    strict_min: bool = False

    def check(self, value: float, owner: str = "") -> float:
        """Return ``value`` as float or raise :class:`ParameterError` naming it."""
        label = f"{owner}.{self.name}" if owner else self.name
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"{label} = {value!r} is not a number (unit {self.unit})") from None
        if not math.isfinite(v):
            raise ParameterError(f"{label} = {v} {self.unit} is not finite")
        if self.minimum is not None:
            if self.strict_min and not v > self.minimum:
                raise ParameterError(
                    f"{label} = {v:g} {self.unit} is out of range: must be > {self.minimum:g} {self.unit}")
            if not self.strict_min and v < self.minimum:
                raise ParameterError(
                    f"{label} = {v:g} {self.unit} is out of range: must be >= {self.minimum:g} {self.unit}")
        if self.maximum is not None and v > self.maximum:
            raise ParameterError(
                f"{label} = {v:g} {self.unit} is out of range: must be <= {self.maximum:g} {self.unit}")
        return v


def positive(name: str, unit: str, description: str, maximum: float | None = None) -> ParamSpec:
    """Spec of a strictly positive quantity (mass, volume, area, bulk modulus ...)."""
    return ParamSpec(name, unit, description, 0.0, maximum, strict_min=True)


def nonnegative(name: str, unit: str, description: str, maximum: float | None = None) -> ParamSpec:
    """Spec of a quantity that may be zero but not negative (damping, leakage ...)."""
    return ParamSpec(name, unit, description, 0.0, maximum)


def anyreal(name: str, unit: str, description: str) -> ParamSpec:
    return ParamSpec(name, unit, description)


class ParameterSet(Mapping):
    """Validated, immutable parameter values of one component, with attribute access."""

    __slots__ = ("_owner", "_specs", "_values")

    def __init__(self, specs: Iterable[ParamSpec], values: Mapping[str, float], owner: str = ""):
        specs = tuple(specs)
        by_name = {s.name: s for s in specs}
        unknown = sorted(set(values) - set(by_name))
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(owner + '.' + u if owner else u for u in unknown)}; "
                f"valid: {', '.join(sorted(by_name))}")
        missing = [s.name for s in specs if s.name not in values]
        if missing:
            raise ParameterError(f"{owner or 'component'}: missing parameter(s) {', '.join(missing)}")
        object.__setattr__(self, "_owner", owner)
        object.__setattr__(self, "_specs", by_name)
        object.__setattr__(self, "_values", {s.name: s.check(values[s.name], owner) for s in specs})

    def __getattr__(self, name: str) -> float:
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError("ParameterSet is immutable; use .replace(...)")

    def __getitem__(self, key: str) -> float:
        return self._values[key]

    def __iter__(self):
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    @property
    def specs(self) -> dict[str, ParamSpec]:
        return dict(self._specs)

    def replace(self, **changes: float) -> "ParameterSet":
        """Return a copy with some values changed (validated again)."""
        values = dict(self._values)
        values.update(changes)
        return ParameterSet(self._specs.values(), values, self._owner)

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v:g}" for k, v in self._values.items())
        return f"ParameterSet({self._owner}: {inner})"


@dataclass(frozen=True)
class ParamEntry:
    """One entry of a paper's parameter file."""

    value: float
    unit: str
    source: str


def load_paper(paper: str) -> dict[str, dict[str, ParamEntry]]:
    """Read ``params/<paper>.toml`` into ``{section: {name: ParamEntry}}``.

    Sections whose name starts with ``meta`` are skipped.
    """
    if paper in _PARSED:
        return _PARSED[paper]
    if paper not in _PARAM_FILES:
        raise ParameterError(f"unknown parameter file {paper!r}; valid: {', '.join(sorted(_PARAM_FILES))}")
    path = PARAM_DIR / f"{paper}.toml"
    raw = tomllib.loads(_PARAM_FILES[paper].decode("utf-8"))
    out: dict[str, dict[str, ParamEntry]] = {}
    for section, entries in raw.items():
        if section.startswith("meta"):
            continue
        out[section] = {}
        for name, entry in entries.items():
            if not isinstance(entry, dict) or not {"value", "unit", "source"} <= set(entry):
                raise ParameterError(f"{path.name}: [{section}] {name} needs value, unit and source")
            out[section][name] = ParamEntry(float(entry["value"]), str(entry["unit"]), str(entry["source"]))
    _PARSED[paper] = out
    return out


def paper_values(paper: str, section: str, specs: Iterable[ParamSpec]) -> dict[str, float]:
    """Values of one section of a paper file, with units checked against ``specs``."""
    data = load_paper(paper)
    if section not in data:
        raise ParameterError(f"{paper}.toml has no section [{section}]; sections: {', '.join(sorted(data))}")
    entries = data[section]
    values = {}
    for spec in specs:
        if spec.name not in entries:
            raise ParameterError(f"{paper}.toml [{section}] lacks {spec.name} ({spec.unit}: {spec.description})")
        entry = entries[spec.name]
        if entry.unit != spec.unit:
            raise ParameterError(
                f"{paper}.toml [{section}] {spec.name} is given in {entry.unit!r}, the code expects {spec.unit!r}")
        values[spec.name] = entry.value
    extra = sorted(set(entries) - {s.name for s in specs})
    if extra:
        raise ParameterError(f"{paper}.toml [{section}] has unknown entries: {', '.join(extra)}")
    return values


def section_overrides(file: str, section: str, specs: Iterable[ParamSpec]) -> dict[str, float]:
    """The entries of one section of a parameter file that override an FMU's defaults (a scenario's
    parameter file gives only what it changes, each with its unit and source); units checked."""
    data = load_paper(file)
    if section not in data:
        raise ParameterError(f"{file}.toml has no section [{section}]; sections: {', '.join(sorted(data))}")
    by_name = {s.name: s for s in specs}
    values = {}
    for name, entry in data[section].items():
        spec = by_name.get(name)
        if spec is None:
            raise ParameterError(f"{file}.toml [{section}] {name}: no such parameter; valid: {', '.join(by_name)}")
        if entry.unit != spec.unit:
            raise ParameterError(
                f"{file}.toml [{section}] {name} is given in {entry.unit!r}, the code expects {spec.unit!r}")
        values[name] = entry.value
    return values


def paper_parameters(paper: str, section: str, specs: Iterable[ParamSpec], **overrides: float) -> ParameterSet:
    """Validated :class:`ParameterSet` from a paper file with optional overrides."""
    specs = tuple(specs)
    values = paper_values(paper, section, specs)
    values.update(overrides)
    return ParameterSet(specs, values, owner=section)
