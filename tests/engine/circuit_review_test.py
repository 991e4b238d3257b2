"""What an engineer composing a circuit runs into (an independent review's findings, each pinned): a
malformed experiment file, a typo in an input target, two valves on one actuator, an edited circuit file,
the one-ODE run's checks, the Circuit API's arguments."""
from __future__ import annotations

import doctest
import os
import shutil
from pathlib import Path

import pytest

import scenarios.circuit
from scenarios.catalogue import CIRCUIT_DIR, EXPERIMENT_DIR, load_scenario
from scenarios.circuit import Circuit, CircuitError
from scenarios.model import ScenarioError
from scenarios.run import run


def _experiment(tmp_path: Path, drop: str = "", add: str = "", replace: tuple[str, str] = ("", "")) -> Path:
    """position_servo's experiment file beside a copy of its circuit, edited."""
    text = (EXPERIMENT_DIR / "position_servo.toml").read_text()
    text = text.replace('circuit = "position_servo"', 'circuit = "circuit.toml"')
    if drop:
        text = "\n".join(ln for ln in text.splitlines() if not ln.startswith(drop)) + "\n"
    if replace[0]:
        assert replace[0] in text
        text = text.replace(*replace)
    shutil.copy(CIRCUIT_DIR / "position_servo.toml", tmp_path / "circuit.toml")
    path = tmp_path / "axis.toml"
    path.write_text(text + add)
    return path


def test_the_circuit_docstring_example_holds():
    assert doctest.testmod(scenarios.circuit).failed == 0


def test_no_headline_plots_the_first_three_outputs(tmp_path):
    sc = load_scenario(str(_experiment(tmp_path, drop="headline")))
    assert sc.experiment.headline == sc.experiment.outputs[:3]


@pytest.mark.parametrize("edit, message", [
    (dict(drop="stop_time"), "no stop_time"),
    (dict(replace=('default = 1000.0', 'value = 1000.0')), "[parameters.Kp] has no default"),
    (dict(replace=('type = "ramp"', 'kind = "ramp"')), '[inputs."load.F_ext"] has no type'),
    (dict(replace=('[inputs."load.F_ext"]', '[inputs."lod.F_ext"]')), "unknown component 'lod'"),
    (dict(replace=('[inputs."load.F_ext"]', '[inputs."load.F_load"]')), "'F_load' is an output of TranslationalLoad"),
])
def test_a_malformed_experiment_file_is_one_line(tmp_path, edit, message):
    with pytest.raises(ScenarioError) as exc:
        load_scenario(str(_experiment(tmp_path, **edit)))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_an_edited_circuit_file_beside_the_experiment_is_read_again(tmp_path):
    sub = tmp_path / "exp"
    sub.mkdir()
    path = _experiment(sub)
    text = (sub / "circuit.toml").read_text()
    (sub / "circuit.toml").unlink()
    (tmp_path / "circuit.toml").write_text(text)
    path.write_text(path.read_text().replace('circuit = "circuit.toml"', 'circuit = "../circuit.toml"'))
    before = load_scenario(str(path)).system.component("load").parameters.get("mass")
    assert before == 20.0
    line = 'load = { fmu = "TranslationalLoad", parameters = "position_servo" }'
    assert line in text
    (tmp_path / "circuit.toml").write_text(text.replace(line, line[:-2] + ", mass = 55.0 }"))
    st = (tmp_path / "circuit.toml").stat()
    os.utime(tmp_path / "circuit.toml", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    after = load_scenario(str(path)).system.component("load").parameters.get("mass")
    assert after == 55.0


def test_a_bad_part_parameter_names_the_circuit_file(tmp_path):
    path = _experiment(tmp_path)
    text = (tmp_path / "circuit.toml").read_text()
    line = 'controller = { fmu = "PIDController", parameters = "position_servo" }'
    (tmp_path / "circuit.toml").write_text(text.replace(line, line[:-2] + ", mass = 5.0 }"))
    with pytest.raises(ScenarioError, match=r"circuit.toml: part controller: PIDController has no parameter 'mass'"):
        load_scenario(str(path))


def test_two_valves_on_one_actuator_are_named_as_such():
    c = Circuit("x")
    for n, fmu in (("v1", "Servovalve"), ("v2", "Servovalve"), ("c1", "Cylinder"), ("c2", "Cylinder")):
        c.add(n, fmu)
    for a, b in (("v1.A", "c1.A"), ("v2.B", "c1.B"), ("v2.A", "c2.A"), ("v1.B", "c2.B")):
        c.connect(a, b)
    with pytest.raises(CircuitError, match=r"v1.A -> c1.A and v2.B -> c1.B: both work ports of c1 must come "
                                           r"from the same valve"):
        c.system()


def _axis() -> Circuit:
    return Circuit("y").add("v", "Servovalve").add("c", "Cylinder").connect("v.A", "c.A").connect("v.B", "c.B")


@pytest.mark.parametrize("kwargs, message", [
    (dict(inputs={"v.u": 0.01}), "give a signal as a dict"),
    (dict(inputs={"v.u": {"type": "constant", "value": 1.0}}, outputs=["c.y"], headline=["c.p_A"]),
     "headline c.p_A not among the recorded outputs"),
    (dict(inputs={"vv.u": {"type": "constant", "value": 1.0}}), "unknown component 'vv'"),
])
def test_circuit_scenario_arguments(kwargs, message):
    with pytest.raises(ScenarioError, match=message):
        _axis().scenario(0.01, 1e-4, **kwargs)


@pytest.mark.parametrize("edit, message", [
    (lambda e: e.steps.update(contrller=1e-3), "unknown component 'contrller'"),
    (lambda e: e.steps.update(controller=-1e-3), "must be > 0 s"),
    (lambda e: setattr(e, "order", [["controller"], ["servovalve"]]), "order must list every component once"),
])
def test_the_one_ode_run_checks_what_the_cosimulation_checks(edit, message):
    sc = load_scenario("position_servo")
    edit(sc.experiment)
    with pytest.raises(ScenarioError, match=message):
        run(sc, one_ode=True, stop_time=0.01)
