"""Data model of a scenario: system structure (from SSP) plus a small experiment.

* :class:`SystemStructure` -- components (instance name, FMU, parameter values)
  and connections, read from and written to ``SystemStructure.ssd``;
* :class:`Experiment` -- stop time, communication steps, ordering, input
  signals, recorded outputs and the scenario's named, settable parameters;
* :class:`Scenario` -- both, with a name, a one-line description and the scenario's hooks.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


class ScenarioError(ValueError):
    """A scenario, component, variable or parameter name or value is wrong."""


@dataclass
class ComponentSpec:
    name: str                      #: instance name, e.g. "valve"
    fmu: str                       #: FMU name, e.g. "ProportionalValve" (file fmus/<fmu>.fmu)
    parameters: dict[str, float] = field(default_factory=dict)  #: overrides of the FMU's start values
    #: the FMU file in an SSP package as its SSD names it (``resources/...fmu``; empty: not read from one)
    source: str = ""


@dataclass(frozen=True)
class Connection:
    src: str      #: "instance.variable" (an output)
    dst: str      #: "instance.variable" (an input)


@dataclass
class SystemStructure:
    name: str
    components: list[ComponentSpec]
    connections: list[Connection]
    description: str = ""

    def component(self, name: str) -> ComponentSpec:
        for c in self.components:
            if c.name == name:
                return c
        raise ScenarioError(f"unknown component {name!r}; valid: {', '.join(c.name for c in self.components)}")


@dataclass
class Signal:
    """An input signal: ``constant``, ``step``, ``ramp``, ``sine`` or ``table``."""

    kind: str
    args: dict[str, Any]


@dataclass
class ScenarioParameter:
    """A named, settable scenario parameter (``--set name=value``)."""

    name: str
    default: float
    unit: str
    description: str
    targets: tuple[str, ...] = ()   #: "instance.parameter" it sets (may be empty: used by signals)
    choices: tuple[str, ...] = ()   #: names accepted for the values 0, 1, 2 ...


@dataclass
class Experiment:
    stop_time: float
    step_size: float                          #: plant communication step [s]
    start_time: float = 0.0
    steps: dict[str, float] = field(default_factory=dict)   #: per-instance communication step [s]
    order: list[list[str]] = field(default_factory=list)    #: groups: Gauss-Seidel between, Jacobi within
    inputs: dict[str, Signal] = field(default_factory=dict)  #: "instance.input" -> signal
    outputs: list[str] = field(default_factory=list)        #: recorded "instance.variable"
    headline: list[str] = field(default_factory=list)       #: signals plotted and checked for accuracy
    output_interval: float | None = None                    #: recording interval (default: step_size)


@dataclass
class Scenario:
    name: str
    description: str
    system: SystemStructure
    experiment: Experiment
    parameters: dict[str, ScenarioParameter] = field(default_factory=dict)
    reference: str = ""           #: name of the monolithic reference model
    source: str = ""              #: file the scenario was read from
    #: ``{(src, dst): "a.P -> b.Q"}``: the circuit's port connection behind each variable connection
    ports: dict = field(default_factory=dict)
    #: ``[hooks]`` of the experiment file: key (derived, metrics, plot) -> "package.module:function"
    #: (:mod:`scenarios.hooks`; imported when first used)
    hooks: dict[str, str] = field(default_factory=dict)
