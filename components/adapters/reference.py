"""The FMU reference pages: one Markdown page per FMU, generated from what the FMU is made of.

A page holds the adapter's description, the equations with their sources (the docstring of the physics
module, where they are written once), and every variable with causality, unit, range, start value and, for
parameters, the ``source`` entry of the parameter file.  ``python build_fmus.py --docs`` writes the pages
into ``docs/fmus/``; the build puts the same page, as HTML, into each FMU as ``documentation/index.html``
(the FMU's documentation entry point in FMI 2.0 and 3.0).  A test regenerates the pages and compares them
with the committed files.
"""
from __future__ import annotations

import html
import importlib
import inspect
import math
import re

from . import FMU_NAMES


def _adapter(name: str):
    return getattr(importlib.import_module(f"{__package__}.{name}"), name)


def _physics_module(cls):
    """The module of the component's physics (where its equations are written)."""
    physics = cls.PHYSICS
    physics = getattr(physics, "__func__", physics)
    return inspect.getmodule(physics)


def _fmt(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float) and (math.isinf(value) or value != value):
        return str(value)
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _sources(cls) -> dict[str, str]:
    from ..parameters import load_paper

    paper, section = cls.DEFAULTS
    if not paper:
        return {}
    return {k: e.source for k, e in load_paper(paper).get(section, {}).items()}


def page(name: str) -> str:
    """The Markdown reference page of FMU ``name``."""
    cls = _adapter(name)
    module = _physics_module(cls)
    sources = _sources(cls)
    defaults = cls.default_values()
    paper, section = cls.DEFAULTS
    lines = [f"# {name}", "", cls.description + ".", "",
             f"Physics: `{module.__name__}` (the adapter `components/adapters/{name}.py` only moves it forward "
             f"between communication points). Co-simulation FMU, FMI 2.0 (`fmus/{name}.fmu`) and FMI 3.0 "
             f"(`fmus/fmi3/{name}.fmu`) with the same variables; FMI 3.0 adds its independent variable "
             f"`{cls.independent_name()}` (value reference 0).", "",
             "## Equations", "", "From the physics module's documentation:", "", "```text",
             inspect.cleandoc(module.__doc__ or "(no docstring)"), "```", ""]
    lines += ["## Parameters", ""]
    if cls.PARAMETERS:
        where = f"`components/params/{paper}.toml`, section `[{section}]`" if paper else "the adapter's defaults"
        lines += [f"Fixed parameters (set before or during initialisation). Defaults from {where}.", "",
                  "| name | unit | min | max | default | description | source |", "|---|---|---|---|---|---|---|"]
        for spec in cls.PARAMETERS:
            lo = "" if spec.minimum is None else (f"> {_fmt(spec.minimum)}" if spec.strict_min else _fmt(spec.minimum))
            lines.append(f"| `{spec.name}` | {spec.unit or '-'} | {lo} | {_fmt(spec.maximum)} | "
                         f"{_fmt(float(defaults[spec.name]))} | {_cell(spec.description)} | "
                         f"{_cell(sources.get(spec.name, '-'))} |")
    else:
        lines.append("None.")
    for title, group, start in (("Inputs", cls.INPUTS, "start"), ("Outputs", cls.OUTPUTS, None)):
        lines += ["", f"## {title}", ""]
        if not group:
            lines.append("None.")
            continue
        lines += [f"| name | unit | min | max | {'start' if start else 'initial'} | description |",
                  "|---|---|---|---|---|---|"]
        for var in group:
            first = _fmt(float(var.start)) if start else "calculated"
            lines.append(f"| `{var.name}` | {var.unit or '-'} | {_fmt(var.minimum)} | {_fmt(var.maximum)} | {first} | "
                         f"{_cell(var.description)} |")
    lines += _ports(name)
    lines += ["", "Outputs are computed at the end of each step (and, in initialisation mode, from the "
              "parameters and inputs set so far); they depend on no input directly.", ""]
    return "\n".join(lines)


def _ports(name: str) -> list[str]:
    """The page's Ports section, from :mod:`components.registry`."""
    from ..registry import FMUS

    spec = FMUS[name]
    physical = [p for p in spec.ports if p.kind != "signal"]
    signals = [p for p in spec.ports if p.kind == "signal"]
    lines = ["", "## Ports", "", "Connect a port with one connection in a circuit (`scenarios/circuits/*.toml`, "
             "[docs/ports.md](../ports.md)); another tool connects its members one by one.", ""]
    for port in physical:
        need = "optional" if port.optional else "must be connected"
        lines += [f"### `{port.name}`: {port.kind}, {port.side} side ({need})", "", port.description + ".", "",
                  "| role | variable | direction | category |", "|---|---|---|---|"]
        kind = port.port_kind
        for role, var in port.members:
            r = kind.role(role)
            direction = "out" if r.source == port.side else "in"
            lines.append(f"| {role} | `{var}` | {direction} | {r.category} |")
        lines.append("")
    if signals:
        lines += ["Signal ports (one value; a rate input, where there is one, takes the source's rate):", ""]
        for port in signals:
            rate = port.variable("rate")
            extra = f", rate `{rate}`" if rate else ""
            need = "" if port.optional or port.side == "out" else " (must be driven)"
            lines.append(f"- `{port.name}`: {'input' if port.side == 'in' else 'output'}{extra}{need}")
    return lines


def index() -> str:
    """The index page of the FMU reference."""
    lines = ["# FMU reference", "", "Generated by `python build_fmus.py --docs` from the adapters, the physics "
             "modules and the parameter files; each FMU carries its page as `documentation/index.html`.", ""]
    for name in FMU_NAMES:
        lines.append(f"- [{name}]({name}.md): {_adapter(name).description}")
    lines.append("")
    return "\n".join(lines)


def pages() -> dict[str, str]:
    """``{file name: text}`` of the whole reference (``README.md`` is the index)."""
    out = {f"{name}.md": page(name) for name in FMU_NAMES}
    out["README.md"] = index()
    return out


def to_html(markdown: str, title: str) -> str:
    """A self-contained HTML rendering of one page (headings, paragraphs, lists, tables, code blocks)."""
    body: list[str] = []
    lines = markdown.splitlines()
    i = 0

    def inline(text: str) -> str:
        text = html.escape(text)
        text = re.sub(r"`([^`]+)`", r"<code>\1</code>", text)
        return re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', text)

    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            body.append("<pre>" + html.escape("\n".join(lines[i + 1:j])) + "</pre>")
            i = j + 1
            continue
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            body.append(f"<h{level}>{inline(line[level:].strip())}</h{level}>")
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                cells = [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", lines[i].strip())[1:-1]]
                if not all(set(c) <= {"-"} for c in cells):
                    rows.append(cells)
                i += 1
            head, *rest = rows
            body.append("<table><tr>" + "".join(f"<th>{inline(c)}</th>" for c in head) + "</tr>"
                        + "".join("<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in rest)
                        + "</table>")
            continue
        elif line.startswith("- "):
            items = []
            while i < len(lines) and lines[i].startswith("- "):
                items.append(f"<li>{inline(lines[i][2:])}</li>")
                i += 1
            body.append("<ul>" + "".join(items) + "</ul>")
            continue
        elif line.strip():
            body.append(f"<p>{inline(line)}</p>")
        i += 1
    return ("<!DOCTYPE html>\n<html><head><meta charset=\"utf-8\"><title>" + html.escape(title) + "</title>"
            "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:collapse}"
            "td,th{border:1px solid #999;padding:2px 6px;vertical-align:top}pre{background:#f4f4f4;padding:1em}"
            "</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n")
