"""Scenario hooks: the experiment file's [hooks] table, their lazy import, the generic metrics, and an engine
that names no paper."""
from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from scenarios.catalogue import load_scenario, resolve_scenario
from scenarios.hooks import HOOK_KEYS, check_hooks, hook, parse_hooks
from scenarios.model import ScenarioError

ROOT = Path(__file__).resolve().parents[2]


def test_hooks_table_is_checked_for_its_form():
    assert parse_hooks(None) == {}
    assert parse_hooks({"metrics": " a.b:c "}) == {"metrics": "a.b:c"}
    with pytest.raises(ScenarioError, match=r"\[hooks\] metric: unknown hook; valid: derived, metrics, plot"):
        parse_hooks({"metric": "a.b:c"}, "x.toml")
    for bad in ("a.b", "a.b:c:d", "a b:c", 3, ""):
        with pytest.raises(ScenarioError, match=r"\[hooks\] plot = .*expected \"package.module:function\""):
            parse_hooks({"plot": bad})
    with pytest.raises(ScenarioError, match="expected a table"):
        parse_hooks("a.b:c")


def _with_hook(key: str, spec: str):
    sc = load_scenario("force_step")
    sc.hooks = {key: spec}
    return sc


def test_a_hook_that_cannot_be_imported_names_key_and_value():
    with pytest.raises(ScenarioError, match=r"force_step.toml: \[hooks\] derived = 'no_such_pkg.mod:f': cannot "
                                            r"import no_such_pkg.mod \(ModuleNotFoundError"):
        hook(_with_hook("derived", "no_such_pkg.mod:f"), "derived")
    with pytest.raises(ScenarioError, match=r"\[hooks\] metrics = 'scenarios.papers.kim_hooks:nothing': "
                                            r"scenarios.papers.kim_hooks has no function nothing"):
        check_hooks(_with_hook("metrics", "scenarios.papers.kim_hooks:nothing"))


def test_a_bad_derived_hook_refuses_the_run_before_it_starts(tmp_path):
    """simulate imports the hook before it sets up the master (no FMU is read from the empty folder)."""
    from scenarios.run import simulate

    resolved = resolve_scenario(_with_hook("derived", "no_such_pkg:f"), {})
    with pytest.raises(ScenarioError, match=r"\[hooks\] derived = 'no_such_pkg:f'"):
        simulate(resolved, tmp_path)


def test_a_study_with_a_bad_hook_is_refused_before_any_run(tmp_path, monkeypatch):
    from scenarios import catalogue
    from scenarios.tools.sweep import check_points

    monkeypatch.setattr(catalogue, "load_scenario", lambda name: _with_hook("metrics", "no_such_pkg:metrics"))
    with pytest.raises(ScenarioError, match=r"\[hooks\] metrics = 'no_such_pkg:metrics': cannot import"):
        check_points("force_step", [{"amplitude": 1.0}], tmp_path)


def test_the_velocity_loop_names_its_hooks_and_the_others_none():
    for name in ("force_step", "force_p_control", "position_pid", "velocity_open_loop"):
        assert load_scenario(name).hooks == {}
    sc = load_scenario("velocity_step")
    assert sorted(sc.hooks) == sorted(HOOK_KEYS)
    from scenarios.papers import kim_hooks

    assert [hook(sc, k) for k in ("derived", "metrics", "plot")] == [kim_hooks.derived, kim_hooks.metrics,
                                                                      kim_hooks.plot]


def _result(t, cols: dict):
    sig = np.zeros(t.shape, dtype=[("time", "f8")] + [(c, "f8") for c in cols])
    sig["time"] = t
    for c, v in cols.items():
        sig[c] = v
    return SimpleNamespace(signals=sig)


def test_generic_metrics_against_a_first_order_step():
    """y = r (1 - exp(-t/tau)) tracking r: the error at the end is exp(-T/tau), no overshoot, settled iff
    the last 50 ms move less than 1 % of r (r (exp(-(T-0.05)/tau) - exp(-T/tau)) in closed form)."""
    from scenarios.tools.metrics import generic_metrics

    r, T = 2.0, 0.5
    t = np.linspace(0.0, T, 5001)
    resolved = SimpleNamespace(experiment=SimpleNamespace(headline=["plant.y", "plant.z"]))
    for tau, settled in ((0.15, False), (0.1, True)):
        assert (r * (np.exp(-(T - 0.05) / tau) - np.exp(-T / tau)) < 0.01 * r) == settled
        y = r * (1 - np.exp(-t / tau))
        m = generic_metrics(resolved, _result(t, {"plant.y": y, "plant.z": -y, "controller.r": np.full_like(t, r)}))
        assert m["steady_state_error"] == pytest.approx(np.exp(-T / tau), rel=1e-9)
        assert m["overshoot_pct"] == 0.0 and m["settled"] == float(settled)
        assert m["plant.y.final"] == pytest.approx(r * (1 - np.exp(-T / tau)))
        assert m["plant.z.max"] == 0.0 and m["plant.y.max"] == m["plant.y.final"]
        assert m["tail_growth"] < 1
    # no reference recorded: no tracking metrics; a growing oscillation grows
    y = np.exp(t) * np.sin(2 * np.pi * 40 * t)
    m = generic_metrics(resolved, _result(t, {"plant.y": y, "plant.z": y}))
    assert "steady_state_error" not in m and m["tail_growth"] > 1


def test_the_engine_names_no_paper():
    """The runner, the master, the hooks and the sweep modules: no paper module, scenario or signal name."""
    engine = [ROOT / "scenarios" / f for f in ("run.py", "master.py", "hooks.py")]
    engine += sorted((ROOT / "scenarios" / "tools").glob("sweep*.py")) + [ROOT / "scenarios" / "tools" / "metrics.py"]
    paper = re.compile(r"\bkim\b|kim_|\bcho\b|cho_|cho2001|kim1992|motor\.omega|cylinder\.F\b|velocity_step|"
                       r"itae|\.papers|reproduce_")
    found = []
    for f in engine:
        for i, line in enumerate(f.read_text().splitlines(), 1):
            if paper.search(line) and not line.lstrip().startswith(("#", ">>>")):
                found.append(f"{f.relative_to(ROOT)}:{i}: {line.strip()}")
    assert not found, "\n".join(found)
