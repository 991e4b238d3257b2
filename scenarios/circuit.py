"""Circuits from ports: parts, their parameters and port connections, expanded into variables.

A circuit names its parts (an instance name, an FMU of :mod:`components.registry`, parameter values) and
connects their **ports** -- ``servovalve.A -> cylinder.A`` -- or, for a plain signal, two variables
(``cylinder.y -> controller.y``).  :meth:`Circuit.system` checks every connection before any FMU is loaded
and expands it into the variable connections the master and the SSD file need:

* both ends exist, are of the same kind and of opposite sides (a valve's work port to a chamber, a rod to a
  load, a signal output to a signal input), their members' units agree, and each input is driven once;
* every hydraulic port is connected (a chamber or a work port left open is almost always a mistake);
* the members both ends have are connected, those of a required role must exist on both.

A wrong connection is a :class:`CircuitError` (a :class:`~scenarios.model.ScenarioError`) of one line naming
both ports.  :meth:`Circuit.order` chooses the step order (:func:`step_order`).

The plain file format is TOML (``scenarios/circuits/<name>.toml``)::

    description = "servovalve, cylinder and mass under a digital PID position loop"
    connections = [
        "controller.u -> servovalve.u",
        "servovalve.A -> cylinder.A",
        "servovalve.B -> cylinder.B",
        "cylinder.rod -> load.flange",
        "cylinder.y -> controller.y",
    ]

    [parts]
    servovalve = "Servovalve"                 # FMU name: the paper's defaults
    cylinder = "Cylinder"
    load = { fmu = "TranslationalLoad", mass = 20.0, stiffness = 0.0 }
    controller = { fmu = "PIDController", kp = 100.0 }

A part's ``parameters = "file"`` takes its parameter values from ``components/params/<file>.toml``, the
section named like the FMU's own (``[servovalve]``, ``[cylinder]``, ``[pid]`` ...; ``section = "..."`` for
another), where each entry carries its unit and source; numbers in the part's table come on top.
"""
from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from components.registry import FMUS, PORT_KINDS, SHARED_PORT_MEMBERS, Port, fmu as registry_fmu

from .model import ComponentSpec, Connection, Scenario, ScenarioError, SystemStructure

CIRCUIT_DIR = Path(__file__).resolve().parent / "circuits"
#: the arrow of a connection in a circuit file (``a.P -> b.Q``; for a physical port the direction is free)
ARROW = "->"


class CircuitError(ScenarioError):
    """A part, port or connection of a circuit is wrong."""


@dataclass
class Part:
    name: str
    fmu: str
    parameters: dict[str, float] = field(default_factory=dict)


@dataclass
class PortConnection:
    """One connection of a circuit as the user wrote it: two ``part.port`` (or ``part.variable``) ends."""

    a: str
    b: str

    def __str__(self) -> str:
        return f"{self.a} {ARROW} {self.b}"


@dataclass
class Expanded:
    """A connection of ports, checked and expanded: the variable connections and the step-order relation."""

    connection: PortConnection
    variables: list[Connection]
    kind: str
    #: (provider part, receiver part) when the provider's value carries its evaluation time (it steps first);
    #: None for a physical coupling without one (the two step together) or a signal
    ordered: tuple[str, str] | None
    coupled: bool       #: a physical port (not a signal): the two parts are coupled both ways


class Circuit:
    """Parts and port connections; :meth:`system` expands them into a checked :class:`SystemStructure`.

    >>> c = Circuit("axis", "servovalve driving a cylinder")
    >>> _ = c.add("servovalve", "Servovalve").add("cylinder", "Cylinder")
    >>> _ = c.connect("servovalve.A", "cylinder.A").connect("servovalve.B", "cylinder.B")
    >>> len(c.system().connections)
    23

    (the cylinder's rod is optional: with no load it moves against nothing)
    """

    def __init__(self, name: str, description: str = ""):
        self.name, self.description = name, description
        self.parts: dict[str, Part] = {}
        self.connections: list[PortConnection] = []

    # --- building --------------------------------------------------------------------------------------------
    def add(self, name: str, fmu: str, parameter_file: str | None = None, section: str | None = None,
            **parameters: float) -> "Circuit":
        """Add part ``name`` made of FMU ``fmu`` with parameter overrides (SI units).

        ``parameter_file``: a file of ``components/params`` whose section ``section`` (default: the FMU's
        own section name, e.g. ``servovalve``) overrides the FMU's paper defaults, each entry with its unit
        and source; keyword overrides come on top."""
        if not name.isidentifier():
            raise CircuitError(f"part name {name!r} must be an identifier (letters, digits, _)")
        if name in self.parts:
            raise CircuitError(f"part {name!r} is added twice")
        if fmu not in FMUS:
            raise CircuitError(f"part {name}: unknown FMU {fmu!r}; valid: {', '.join(FMUS)}")
        values: dict[str, float] = {}
        spec = FMUS[fmu]
        if parameter_file:
            from components.parameters import ParameterError, section_overrides

            try:
                values = section_overrides(parameter_file, section or spec.defaults[1] or fmu.lower(),
                                           spec.parameter_specs())
            except ParameterError as exc:
                raise CircuitError(f"part {name}: {exc}") from None
        known = {p.name for p in spec.parameter_specs()}
        for k, v in parameters.items():
            if k not in known:
                raise CircuitError(f"part {name}: {fmu} has no parameter {k!r}; valid: {', '.join(sorted(known))}")
            values[k] = float(v)
        self.parts[name] = Part(name, fmu, values)
        return self

    def connect(self, a: str, b: str) -> "Circuit":
        """Connect ``part.port`` (or ``part.variable``) ``a`` to ``b``; checked by :meth:`system`."""
        self.connections.append(PortConnection(a.strip(), b.strip()))
        return self

    # --- checking and expanding ------------------------------------------------------------------------------
    def _end(self, ref: str, conn: PortConnection) -> tuple[Part, Port]:
        part_name, _, port_name = ref.partition(".")
        if not port_name:
            raise CircuitError(f"{conn}: {ref!r} is not part.port")
        part = self.parts.get(part_name)
        if part is None:
            raise CircuitError(f"{conn}: unknown part {part_name!r}; parts: {', '.join(self.parts)}")
        spec = registry_fmu(part.fmu)
        port = spec.port(port_name)
        if port is None:
            found = spec.var(port_name)
            if found is None:
                ports = ", ".join(p.name for p in spec.ports if p.kind != "signal")
                signals = ", ".join(v.name for v in (*spec.inputs, *spec.outputs))
                raise CircuitError(f"{conn}: {part.fmu} {part_name!r} has no port or variable {port_name!r}; "
                                   f"ports: {ports or 'none'}; variables: {signals}")
            causality, var = found
            port = Port(port_name, "signal", "out" if causality == "output" else "in", (("value", port_name),))
        return part, port

    def expand(self, conn: PortConnection) -> Expanded:
        """Check one connection and expand it into variable connections (:class:`CircuitError` if wrong)."""
        (pa, a), (pb, b) = self._end(conn.a, conn), self._end(conn.b, conn)
        if pa.name == pb.name:
            raise CircuitError(f"{conn}: connects part {pa.name!r} to itself")
        if a.kind != b.kind:
            raise CircuitError(f"{conn}: {conn.a} is a {a.kind} port ({a.side}), {conn.b} a {b.kind} port "
                               f"({b.side}); connect ports of the same kind")
        kind = PORT_KINDS[a.kind]
        if a.side == b.side and a.kind == "signal":
            what = "outputs; connect an output to an input" if a.side == "out" else "inputs; drive an input from an output"
            raise CircuitError(f"{conn}: {conn.a} and {conn.b} are both {what}")
        if a.side == b.side:
            other = kind.sides[1] if a.side == kind.sides[0] else kind.sides[0]
            raise CircuitError(f"{conn}: both ends are {a.kind} {a.side} ports; a {a.side} port connects to a "
                               f"{other} port")
        if a.kind == "signal" and a.side == "in":
            raise CircuitError(f"{conn}: {conn.a} is an input and {conn.b} an output; write it "
                               f"{conn.b} {ARROW} {conn.a}")
        ends = {a.side: (pa, a, conn.a), b.side: (pb, b, conn.b)}
        variables = []
        for role in kind.roles:
            src_part, src_port, src_ref = ends[role.source]
            dst_side = kind.sides[1] if role.source == kind.sides[0] else kind.sides[0]
            dst_part, dst_port, dst_ref = ends[dst_side]
            sv, dv = src_port.variable(role.name), dst_port.variable(role.name)
            if sv is None or dv is None:
                if role.required:
                    missing = src_ref if sv is None else dst_ref
                    raise CircuitError(f"{conn}: {missing} has no {role.name} member, which a {a.kind} "
                                       f"connection needs")
                continue
            su = registry_fmu(src_part.fmu).var(sv)[1].unit
            du = registry_fmu(dst_part.fmu).var(dv)[1].unit
            if su and du and su != du:
                raise CircuitError(f"{conn}: unit mismatch: {src_part.name}.{sv} is in {su}, "
                                   f"{dst_part.name}.{dv} in {du}")
            variables.append(Connection(f"{src_part.name}.{sv}", f"{dst_part.name}.{dv}"))
        timed = [r for r in kind.roles if r.category == "time"]
        ordered = None
        if a.kind != "signal" and timed:
            provider_side = timed[0].source
            provider, provider_port, _ = ends[provider_side]
            receiver = ends[kind.sides[1] if provider_side == kind.sides[0] else kind.sides[0]][0]
            if provider_port.variable(timed[0].name) is not None:
                ordered = (provider.name, receiver.name)
        return Expanded(conn, variables, a.kind, ordered, a.kind != "signal")

    def expanded(self) -> list[Expanded]:
        """Every connection checked and expanded; each input driven once, every hydraulic port connected."""
        if not self.parts:
            raise CircuitError(f"circuit {self.name!r} has no parts")
        out = [self.expand(c) for c in self.connections]
        driven: dict[str, tuple[str, PortConnection]] = {}
        for e in out:
            for v in e.variables:
                first = driven.get(v.dst)
                if first is not None and first[0] != v.src:   # the same member of two work ports is fine
                    inst, member = v.dst.split(".", 1)
                    if member in SHARED_PORT_MEMBERS and first[1] is not e.connection:
                        raise CircuitError(
                            f"{first[1]} and {e.connection}: both work ports of {inst} must come from the same "
                            f"valve ({inst} takes one {', '.join(SHARED_PORT_MEMBERS)} for both; two valves on "
                            f"one actuator are not supported yet)")
                    raise CircuitError(f"{v.dst} is driven twice: by {first[1]} and by {e.connection}")
                driven[v.dst] = (v.src, e.connection)
        used = {(ref.split(".", 1)[0], ref.split(".", 1)[1]) for e in out for ref in (e.connection.a, e.connection.b)}
        for part in self.parts.values():
            for port in registry_fmu(part.fmu).ports:
                if port.kind == "hydraulic" and (part.name, port.name) not in used:
                    raise CircuitError(f"{part.name}.{port.name} ({part.fmu} {port.description}) is left open; "
                                       f"connect it, e.g. '{_example(self, part, port)}'")
                if port.kind in ("translational", "rotational") and not port.optional \
                        and (part.name, port.name) not in used:
                    raise CircuitError(f"{part.name}.{port.name} ({part.fmu}: {port.description}) is left open")
        return out

    def system(self) -> SystemStructure:
        """The checked :class:`SystemStructure`: parts in the order added, variable connections port by port."""
        comps = [ComponentSpec(p.name, p.fmu, dict(p.parameters)) for p in self.parts.values()]
        conns, seen = [], set()
        for e in self.expanded():
            for v in e.variables:
                if (v.src, v.dst) not in seen:      # two work ports of one valve share pS, pT, p_tr, orifice, t_Q
                    seen.add((v.src, v.dst))
                    conns.append(v)
        return SystemStructure(self.name, comps, conns, self.description)

    def port_of(self) -> dict[tuple[str, str], str]:
        """``{(src, dst): "a.P -> b.Q"}``: the port connection each variable connection comes from (the
        first one, for members two ports share)."""
        out: dict[tuple[str, str], str] = {}
        for e in self.expanded():
            for v in e.variables:
                out.setdefault((v.src, v.dst), str(e.connection))
        return out

    def order(self) -> list[list[str]]:
        """The step order (:func:`step_order`)."""
        return step_order(self.parts, self.expanded())

    def scenario(self, stop_time: float, step_size: float, *, inputs: dict | None = None,
                 outputs: list[str] | tuple[str, ...] = (), headline: list[str] | tuple[str, ...] = (),
                 steps: dict[str, float] | None = None, output_interval: float | None = None,
                 order: list[list[str]] | None = None, name: str | None = None) -> Scenario:
        """A runnable scenario of this circuit: ``run``, ``export_ssp`` and the sweep take it like a name.

        ``inputs``: ``{"instance.input": {"type": "step", "time": 0.0, "final": 1.0}}`` as in an experiment
        file's ``[inputs]``; ``steps``: per-instance communication steps (a controller's sample time);
        ``outputs``: recorded ``instance.variable`` (``"all"``: everything); ``headline``: plotted ones.
        """
        from .catalogue import _check_driven, _check_input_targets
        from .model import Experiment, Signal

        sigs = {}
        for target, spec in (inputs or {}).items():
            if not isinstance(spec, dict):
                raise CircuitError(f"inputs[{target!r}] = {spec!r}: give a signal as a dict, e.g. "
                                   f"{{\"type\": \"constant\", \"value\": {spec!r}}}")
            spec = dict(spec)
            if "type" not in spec:
                raise CircuitError(f"inputs[{target!r}] has no type (constant, step, ramp, sine, table)")
            kind = spec.pop("type")
            sigs[target] = Signal(kind, spec)
        exp = Experiment(stop_time=float(stop_time), step_size=float(step_size), steps=dict(steps or {}),
                         order=[list(g) for g in order] if order else self.order(), inputs=sigs,
                         outputs=list(outputs) or list(headline), headline=list(headline) or list(outputs)[:3],
                         output_interval=output_interval)
        recorded = set(exp.outputs)
        missing = [h for h in exp.headline if h not in recorded and "all" not in recorded]
        if missing:
            raise CircuitError(f"headline {', '.join(missing)} not among the recorded outputs; add to outputs")
        sc = Scenario(name or self.name, self.description, self.system(), exp, {}, "", "")
        _check_input_targets(sc)
        _check_driven(sc, self)
        sc.ports = self.port_of()
        return sc

    # --- files -----------------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, name: str, raw: dict, where: str = "") -> "Circuit":
        where = where or name
        c = cls(name, str(raw.get("description", "")))
        parts = raw.get("parts")
        if not isinstance(parts, dict) or not parts:
            raise CircuitError(f"{where}: no [parts] table")
        for pname, value in parts.items():
            if isinstance(value, str):
                c.add(pname, value)
            elif isinstance(value, dict) and isinstance(value.get("fmu"), str):
                params = {k: v for k, v in value.items() if k not in ("fmu", "parameters", "section")}
                for k, v in params.items():
                    if not isinstance(v, (int, float)) or isinstance(v, bool):
                        raise CircuitError(f"{where}: parts.{pname}.{k} = {v!r} is not a number")
                try:
                    c.add(pname, value["fmu"], value.get("parameters"), value.get("section"), **params)
                except CircuitError as exc:
                    raise CircuitError(f"{where}: {exc}") from None
            else:
                raise CircuitError(f"{where}: parts.{pname} must be an FMU name or a table with fmu = \"...\"")
        conns = raw.get("connections", [])
        if not isinstance(conns, list):
            raise CircuitError(f"{where}: connections must be a list of \"part.port {ARROW} part.port\"")
        for text in conns:
            if not isinstance(text, str) or text.count(ARROW) != 1:
                raise CircuitError(f"{where}: connection {text!r} is not \"part.port {ARROW} part.port\"")
            a, b = (s.strip() for s in text.split(ARROW))
            c.connect(a, b)
        unknown = set(raw) - {"description", "parts", "connections"}
        if unknown:
            raise CircuitError(f"{where}: unknown keys {sorted(unknown)}; valid: description, connections, parts")
        return c

    @classmethod
    def read(cls, path: Path | str) -> "Circuit":
        """A circuit from its TOML file."""
        path = Path(path)
        try:
            with path.open("rb") as fh:
                raw = tomllib.load(fh)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise CircuitError(f"cannot read circuit {path}: {exc}") from None
        return cls.from_dict(path.stem, raw, str(path))

    def write_ssd(self, path: Path | str) -> None:
        """SystemStructure.ssd of the circuit: connectors of every connected variable, each connection's
        ``description`` naming the port connection it belongs to (so a user of another tool finds the groups)."""
        from .ssp import write_ssd

        system = self.system()
        ports = self.port_of()
        connectors: dict[str, dict[str, tuple[str, str]]] = {}
        used = {ref for c in system.connections for ref in (c.src, c.dst)}
        for part in self.parts.values():
            spec = registry_fmu(part.fmu)
            # every output (a tool records them), only the connected inputs (a tool that drives every declared
            # input would otherwise overwrite the ones the experiment drives)
            connectors[part.name] = {v.name: (causality, v.unit) for causality, group in
                                     (("input", spec.inputs), ("output", spec.outputs)) for v in group
                                     if causality == "output" or f"{part.name}.{v.name}" in used}
        write_ssd(system, path, connectors, descriptions={(c.src, c.dst): ports[(c.src, c.dst)]
                                                          for c in system.connections})


def _example(circuit: Circuit, part: Part, port: Port) -> str:
    want = "valve" if port.side == "chamber" else "chamber"
    for other in circuit.parts.values():
        if other is part:
            continue
        for p in registry_fmu(other.fmu).ports:
            if p.kind == port.kind and p.side == want and p.name == port.name:
                return f"{other.name}.{p.name} {ARROW} {part.name}.{port.name}" if want == "valve" else \
                    f"{part.name}.{port.name} {ARROW} {other.name}.{p.name}"
    return f"VALVE.{port.name} {ARROW} {part.name}.{port.name}" if want == "valve" else \
        f"{part.name}.{port.name} {ARROW} ACTUATOR.{port.name}"


def step_order(parts: dict[str, Part], expanded: list[Expanded]) -> list[list[str]]:
    """Groups of parts in stepping order (Gauss-Seidel between groups, Jacobi within one).

    * controllers first: they sample the plant's outputs at the step start and hold their command;
    * then the plant: a part whose port value carries its evaluation time (a valve's ``t_Q``, a translational
      load's ``t_F``) steps before the part it feeds, which then reads the value at the same step's end
      instead of a step late; parts coupled by a port without one (a motor and its rotational load) step
      together; groups by longest path;
    * signal sources last: everyone reads their value at the step start, the rate carries it over the step.
    """
    role = {n: FMUS[p.fmu].role for n, p in parts.items()}
    plant = [n for n in parts if role[n] not in ("controller", "source")]
    cluster = {n: n for n in plant}

    def find(n):
        while cluster[n] != n:
            cluster[n] = cluster[cluster[n]]
            n = cluster[n]
        return n

    for e in expanded:
        if e.coupled and e.ordered is None:
            ends = [r.split(".", 1)[0] for r in (e.connection.a, e.connection.b)]
            if all(x in cluster for x in ends):
                cluster[find(ends[0])] = find(ends[1])
    before: dict[str, set[str]] = {}
    for e in expanded:
        if e.ordered and all(x in cluster for x in e.ordered):
            p, r = find(e.ordered[0]), find(e.ordered[1])
            if p == r:
                raise CircuitError(f"{e.connection}: the two parts are also coupled without an evaluation time; "
                                   f"the step order is ambiguous")
            before.setdefault(r, set()).add(p)
    level: dict[str, int] = {}

    def depth(c, path=()):
        if c in path:
            raise CircuitError(f"the parts {', '.join(path)} feed each other in a loop of timed ports; "
                               f"no step order puts each provider first")
        if c not in level:
            level[c] = 1 + max((depth(p, path + (c,)) for p in before.get(c, ())), default=-1)
        return level[c]

    groups: dict[int, list[str]] = {}
    for n in plant:
        groups.setdefault(depth(find(n)), []).append(n)
    order = [[n for n in parts if role[n] == "controller"]]
    order += [groups[k] for k in sorted(groups)]
    order.append([n for n in parts if role[n] == "source"])
    return [g for g in order if g]


def circuit_names() -> list[str]:
    return sorted(p.stem for p in CIRCUIT_DIR.glob("*.toml"))


def load_circuit(name: str | Path) -> Circuit:
    """A circuit by name (``scenarios/circuits/<name>.toml``) or path."""
    path = Path(name)
    if path.suffix != ".toml":
        path = CIRCUIT_DIR / f"{name}.toml"
        if not path.exists():
            raise CircuitError(f"unknown circuit {name!r}; valid: {', '.join(circuit_names())}")
    return Circuit.read(path)


SYSTEM_DIR = Path(__file__).resolve().parent / "systems"


def write_systems(folder: Path | str = SYSTEM_DIR) -> list[Path]:
    """Write ``<folder>/<circuit>.ssd`` for every circuit of ``scenarios/circuits`` (the committed SSD files
    are these; a test regenerates them and compares)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name in circuit_names():
        path = folder / f"{name}.ssd"
        load_circuit(name).write_ssd(path)
        written.append(path)
    return written


if __name__ == "__main__":   # python -m scenarios.circuit: regenerate scenarios/systems/*.ssd
    for p in write_systems():
        print(p.relative_to(Path.cwd()) if p.is_relative_to(Path.cwd()) else p)
