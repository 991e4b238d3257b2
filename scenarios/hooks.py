"""Scenario hooks: the scenario-specific parts of a run, named in its experiment file.

The engine (runner, master, sweep) knows no paper.  What one scenario needs beyond its FMU outputs -- columns
computed from them, metrics of its own, what its plot draws beside a signal -- is a function beside the papers,
named in the experiment file's ``[hooks]`` table as ``"package.module:function"``::

    [hooks]
    derived = "mypackage.my_hooks:derived"
    metrics = "mypackage.my_hooks:metrics"
    plot = "mypackage.my_hooks:plot"

(the papers' hooks are in ``scenarios/papers/*_hooks.py``, named by the experiment files that need them).

The keys (:data:`HOOK_KEYS`) and what each function is called with:

``derived(resolved, result) -> CosimResult``
    After every run (also a failed or interrupted one, with the rows it has): return the result with extra
    columns (``result.signals`` replaced by a structured array with more fields, their units added to
    ``result.units``).  Recorded in the CSV like any output.
``metrics(resolved, result, generic) -> dict[str, float]``
    In a sweep, after a successful run: ``generic`` is what :func:`scenarios.tools.metrics.generic_metrics`
    computed; the hook returns the metrics to record (usually ``generic`` updated with its own).
``plot(ax, column, result, scale) -> None``
    For each panel of the run's PNG, after ``column`` is drawn as ``result[column] * scale`` (display units):
    add curves or a legend to ``ax`` (a matplotlib Axes).

``resolved`` is the :class:`~scenarios.catalogue.ResolvedScenario` that ran, ``result`` its
:class:`~scenarios.master.CosimResult`.  A scenario without a hook gets the generic behaviour: no extra
columns, :func:`~scenarios.tools.metrics.generic_metrics`, the plain plot.

Hooks are imported when first used (:func:`hook`), never when the experiment file is read; a hook that cannot
be imported is a :class:`~scenarios.model.ScenarioError` naming the file, the key and the value.
"""
from __future__ import annotations

import importlib
import re
from typing import Callable

from .model import Scenario, ScenarioError

#: the keys of an experiment file's ``[hooks]`` table
HOOK_KEYS = ("derived", "metrics", "plot")
_SPEC = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")

_RESOLVED: dict[str, Callable] = {}


def parse_hooks(raw, source: str = "") -> dict[str, str]:
    """The ``[hooks]`` table of an experiment file, checked for its form only (nothing is imported)."""
    where = f"{source}: " if source else ""
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ScenarioError(f"{where}hooks = {raw!r}: expected a table [hooks] with keys {', '.join(HOOK_KEYS)}")
    out = {}
    for key, value in raw.items():
        if key not in HOOK_KEYS:
            raise ScenarioError(f"{where}[hooks] {key}: unknown hook; valid: {', '.join(HOOK_KEYS)}")
        if not isinstance(value, str) or not _SPEC.match(value.strip()):
            raise ScenarioError(f"{where}[hooks] {key} = {value!r}: expected \"package.module:function\"")
        out[key] = value.strip()
    return out


def load_hook(key: str, spec: str, source: str = "") -> Callable:
    """The function ``spec`` (``"package.module:function"``) names, imported once per process."""
    fn = _RESOLVED.get(spec)
    if fn is not None:
        return fn
    where = f"{source}: " if source else ""
    module_name, _, attr = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except Exception as exc:              # noqa: BLE001 -- ImportError, or the module's own error on import
        raise ScenarioError(f"{where}[hooks] {key} = {spec!r}: cannot import {module_name} "
                            f"({type(exc).__name__}: {(str(exc).splitlines() or [''])[0][:200]})") from None
    fn = getattr(module, attr, None)
    if not callable(fn):
        raise ScenarioError(f"{where}[hooks] {key} = {spec!r}: {module_name} has no function {attr}")
    _RESOLVED[spec] = fn
    return fn


def hook(scenario: Scenario, key: str) -> Callable | None:
    """The scenario's ``key`` hook, or ``None`` if its experiment file names none."""
    if key not in HOOK_KEYS:
        raise ValueError(f"unknown hook key {key!r}; valid: {', '.join(HOOK_KEYS)}")
    spec = scenario.hooks.get(key)
    return load_hook(key, spec, scenario.source) if spec else None


def check_hooks(scenario: Scenario) -> None:
    """Import every hook the scenario names (a study checks them before any worker starts)."""
    for key in scenario.hooks:
        hook(scenario, key)
