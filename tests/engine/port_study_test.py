"""Ports for users of other tools: docs/ports.md names every role, and what connecting only part of a port costs.

The accuracy claims are measured against the monolithic Radau reference of the same physics
(:func:`scenarios.reference.simulate_reference`), not against outputs of the co-simulation.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from components.registry import CATEGORIES, FMUS, PORT_KINDS, coupling_categories, inputs_in
from scenarios.catalogue import resolve_scenario
from scenarios.reference import simulate_reference
from scenarios.run import simulate
from scenarios.tools import port_study

ROOT = Path(__file__).resolve().parents[2]
DOC = ROOT / "docs" / "ports.md"


def _section(text: str, kind: str) -> str:
    """The part of docs/ports.md under the heading ``### `kind` ...`` (up to the next heading)."""
    m = re.search(rf"^### `{kind}`.*?$(.*?)(?=^#)", text, re.S | re.M)
    assert m, f"docs/ports.md has no section '### `{kind}`'"
    return m.group(1)


@pytest.mark.parametrize("kind", list(PORT_KINDS))
def test_ports_page_names_every_role_with_category_and_side(kind):
    """Every role of every port kind is a row ``| `role` | category | published by |`` of its kind's section."""
    section = _section(DOC.read_text(encoding="utf-8"), kind)
    for role in PORT_KINDS[kind].roles:
        row = f"| `{role.name}` | {role.category} | {role.source} |"
        assert row in section, f"docs/ports.md, section {kind}: no row {row!r}"


def test_ports_page_names_every_category_and_fmu():
    text = DOC.read_text(encoding="utf-8")
    for cat in CATEGORIES:
        assert f"| `{cat}` |" in text, cat
    for name in FMUS:
        assert f"(fmus/{name}.md)" in text, name


@pytest.mark.parametrize("coupling", ["zoh", "value", "value+point+slope", "value+point+slope+rate+time",
                                      "interface_jacobian"])
@pytest.mark.parametrize("scenario", ["force_step", "position_pid", "cavitation_overrunning_load"])
def test_study_counts_the_connections_the_master_keeps(scenario, coupling):
    """The study's count of variable connections per level is what the master connects: every connection
    except those into an input of a left-out category (:func:`components.registry.inputs_in`, the master's
    rule)."""
    rs = resolve_scenario(scenario, {})
    left_out = set(CATEGORIES) - coupling_categories(coupling)
    fmu_of = {c.name: c.fmu for c in rs.system.components}
    kept = [c for c in rs.system.connections
            if c.dst.split(".", 1)[1] not in inputs_in(fmu_of[c.dst.split(".", 1)[0]], left_out)]
    level = port_study.uniform_level(coupling, coupling)
    assert port_study.connection_count(rs, level) == len(kept)
    if coupling == "interface_jacobian":
        assert len(kept) == len(rs.system.connections)


def test_mixed_level_leaves_out_only_its_kinds_members():
    level = port_study.parse_level("mixed=hydraulic:full,translational:zoh")
    assert level.categories["hydraulic"] == frozenset(CATEGORIES)
    assert level.categories["translational"] == frozenset({"value", "point"})
    assert level.categories["signal"] == frozenset(CATEGORIES)
    rs = resolve_scenario("force_step", {})
    dropped = {c.dst for c in rs.system.connections if not port_study.keep(rs, level, c.dst)}
    assert dropped == {"cylinder.k_load", "cylinder.b_load", "cylinder.dF_dt", "cylinder.t_F"}


# --- the claim of docs/ports.md: a host that connects only values and operating points needs a ten times
# smaller step on the stiff force system; with slopes, rates and times the paper's step is 0.1 % accurate at
# ten times the step ----------------------------------------------------------------------------------------
WINDOW = dict(stop_time=0.05)      # the step and the hydraulic transient (port_study.STUDY)


def _errors(fmu_dir, coupling, h, ref):
    rs = resolve_scenario("force_step", dict(WINDOW, coupling=coupling, step_size=h, output_interval=h))
    r = simulate(rs, fmu_dir)
    if r.error:
        return None
    out = {}
    for col in rs.experiment.headline:
        x = r[col]
        if not np.all(np.isfinite(x)):
            return None
        b = np.interp(r.time, ref["time"], ref[col])
        out[col] = float(np.max(np.abs(x - b)) / np.ptp(ref[col]))
    return out


@pytest.fixture(scope="module")
def force_reference():
    return simulate_reference(resolve_scenario("force_step", dict(WINDOW, output_interval=1e-4))).signals


def test_at_ten_times_the_step_full_coupling_is_within_0p1_percent_and_values_only_is_not(fmu_dir, force_reference):
    h = 1e-3
    full = _errors(fmu_dir, "interface_jacobian", h, force_reference)
    assert full is not None and max(full.values()) <= 1e-3, full
    # the orifice edges are not what makes the difference here: slopes, rates and times alone do it too
    no_edges = _errors(fmu_dir, "value+point+slope+rate+time", h, force_reference)
    assert no_edges is not None and max(no_edges.values()) <= 1e-3, no_edges
    slopes = _errors(fmu_dir, "value+point+slope", h, force_reference)
    assert slopes is not None and max(slopes.values()) > 1e-3, slopes     # stable, but not 0.1 %
    zoh = _errors(fmu_dir, "zoh", h, force_reference)
    assert zoh is None or max(zoh.values()) > 0.1, zoh                     # diverges (or is off by > 10 %)


def test_values_only_needs_the_small_step_and_points_change_nothing_without_slopes(fmu_dir, force_reference):
    h = 1e-4
    zoh = _errors(fmu_dir, "zoh", h, force_reference)
    value = _errors(fmu_dir, "value", h, force_reference)
    assert zoh is not None and max(zoh.values()) <= 1e-2, zoh            # within 1 % at a tenth of it
    assert value == pytest.approx(zoh, rel=1e-9, abs=1e-12)              # the points only matter with slopes


def test_study_command_runs(fmu_dir, tmp_path, capsys):
    out = tmp_path / "s.json"
    code = port_study.main(["force_step", "--fmu-dir", str(fmu_dir), "--set", "stop_time=0.005",
                            "--level", "full=full", "--max-steps", "60", "--json", str(out)])
    assert code == 0
    text = capsys.readouterr().out
    assert "| full | value+point+slope+rate+time+edge |" in text
    import json

    data = json.loads(out.read_text())
    level = data["studies"][0]["levels"][0]
    assert level["connections"] == len(resolve_scenario("force_step", {}).system.connections)
    assert level["largest_within"] is not None
    assert port_study.main(["force_step", "--level", "bad"]) == 2
    assert port_study.main(["force_step", "--level", "x=foo"]) == 2
    assert port_study.main(["force_step", "--level", "x=pneumatic:zoh"]) == 2


@pytest.mark.parametrize("scenario", ["velocity_step", "position_servo"])
def test_counts_of_the_other_circuits(scenario):
    """The counts are generic: the motor and servovalve circuits are counted from the registry too (ppcv_motor
    resolves once the two-chamber GearMotor is in)."""
    rs = resolve_scenario(scenario, {})
    rows = port_study.port_counts(rs, port_study.uniform_level("zoh", "zoh"))
    kinds = {r["kind"] for r in rows}
    assert "hydraulic" in kinds
    for r in rows:
        if r["kind"] == "hydraulic":
            assert r["variables"] == 3                  # flow, flow_point, pressure
        if r["kind"] == "rotational":
            assert (r["variables"], r["of"]) == (4, 5)  # all but the damping
