"""docs/howto-circuit.md: its Python block runs as written (from parts to plot, under 30 lines), and the
figures the page states about it are true."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
PAGE = ROOT / "docs" / "howto-circuit.md"


def _python_block() -> str:
    blocks = re.findall(r"```python\n(.*?)```", PAGE.read_text(encoding="utf-8"), flags=re.S)
    assert blocks, "docs/howto-circuit.md has no python block"
    return blocks[0]


def test_the_worked_example_is_under_30_lines():
    lines = [ln for ln in _python_block().splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert len(lines) < 30, len(lines)


def test_the_worked_example_runs_as_written(fmu_dir, tmp_path, monkeypatch, capsys):
    import importlib

    run_module = importlib.import_module("scenarios.run")     # (scenarios.run is also the function's name)
    monkeypatch.setattr(run_module, "DEFAULT_FMU_DIR", fmu_dir)   # the page's "FMUs from fmus/"
    monkeypatch.chdir(tmp_path)
    ns: dict = {}
    exec(compile(_python_block(), str(PAGE), "exec"), ns)
    result, reference = ns["result"], ns["reference"]
    assert result.ok, result.error
    assert (tmp_path / "my_axis.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert re.search(r"y\(0\.5 s\) = [0-9.]+ mm, one ODE [0-9.]+ mm", printed), printed
    # the 10 mm step is reached, and the co-simulation is the one ODE's to 0.1 % of the stroke moved
    assert result["cylinder.y"][-1] == pytest.approx(0.01, rel=0.02)
    b = np.interp(result.time, reference.time, reference["cylinder.y"])
    assert np.max(np.abs(result["cylinder.y"] - b)) <= 1e-3 * 0.01


def test_the_stated_connection_count():
    """'here 5 connections become 35 variable connections'."""
    from scenarios.catalogue import resolve_scenario

    rs = resolve_scenario("position_servo")
    stated = re.search(r"here (\d+) connections become (\d+) variable connections", PAGE.read_text("utf-8"))
    assert stated, "the page no longer states the count"
    assert len(set(rs.scenario.ports.values())) == int(stated.group(1))
    assert len(rs.system.connections) == int(stated.group(2))
