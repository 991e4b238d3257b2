"""Circuits from ports (scenarios/circuit.py) and the port registry (components/registry.py).

Every check here runs before any FMU is loaded: no FMUs are built for this file."""
from __future__ import annotations

import importlib

import pytest

from components.adapters import FMU_NAMES
from components.registry import FMUS, JACOBIAN_CATEGORIES, PORT_KINDS, check_registry, jacobian_inputs, rate_input
from scenarios.circuit import Circuit, CircuitError, circuit_names, load_circuit, write_systems
from scenarios.model import ScenarioError


def test_registry_is_consistent():
    assert check_registry() == []
    assert list(FMUS) == list(FMU_NAMES)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_adapters_take_their_tables_from_the_registry(name):
    cls = getattr(importlib.import_module(f"components.adapters.{name}"), name)
    assert tuple(cls.INPUTS) == FMUS[name].inputs
    assert tuple(cls.OUTPUTS) == FMUS[name].outputs
    assert cls.description == FMUS[name].description
    assert tuple(cls.PARAMETERS) == tuple(FMUS[name].parameter_specs())
    if name != "SignalSource":            # its defaults are the signal module's, not a parameter file's
        assert cls.DEFAULTS == FMUS[name].defaults


def test_jacobian_inputs_are_the_non_value_members():
    cyl = jacobian_inputs("Cylinder")
    assert {"dQA_dpA", "t_Q", "kSA", "orifice", "k_load", "dF_dt", "t_F"} <= cyl
    assert not cyl & {"Q_A", "Q_B", "p_A_lin", "F_load", "m_load", "y_lin"}
    assert jacobian_inputs("ProportionalValve") == {"dpA_dt", "dpB_dt", "dvi_dt"}
    assert jacobian_inputs("SignalSource") == frozenset()
    for spec in FMUS.values():
        for port in spec.ports:
            for role, var in port.members:
                if PORT_KINDS[port.kind].role(role).category in JACOBIAN_CATEGORIES and \
                        any(v.name == var for v in spec.inputs):
                    assert var in jacobian_inputs(spec.name)


@pytest.mark.parametrize("fmu, var, rate", [("ProportionalValve", "v_i", "dvi_dt"), ("Servovalve", "u", "du_dt"),
                                            ("TranslationalLoad", "F_ext", "dFext_dt"), ("RotationalLoad", "T_ext", None),
                                            ("PIDController", "r", None), ("Cylinder", "Q_A", None)])
def test_rate_inputs_come_from_the_signal_ports(fmu, var, rate):
    assert rate_input(fmu, var) == rate


def test_committed_ssd_files_are_the_generated_ones(tmp_path):
    from scenarios.circuit import SYSTEM_DIR

    written = write_systems(tmp_path)
    assert sorted(p.name for p in written) == sorted(p.name for p in SYSTEM_DIR.glob("*.ssd"))
    for p in written:
        assert p.read_bytes() == (SYSTEM_DIR / p.name).read_bytes(), f"{p.name}: run python -m scenarios.circuit"


@pytest.mark.parametrize("name", circuit_names())
def test_every_circuit_expands_and_its_ssd_validates(name, tmp_path):
    from scenarios.ssp import read_ssd, validate

    c = load_circuit(name)
    c.write_ssd(tmp_path / "s.ssd")
    assert validate(tmp_path / "s.ssd") == []
    back = read_ssd(tmp_path / "s.ssd")
    assert [(x.src, x.dst) for x in back.connections] == [(x.src, x.dst) for x in c.system().connections]


def _axis() -> Circuit:
    c = Circuit("axis")
    c.add("valve", "Servovalve").add("cyl", "Cylinder").add("load", "TranslationalLoad")
    return c


def test_a_work_port_expands_by_role_in_both_directions():
    c = _axis()
    c.connect("valve.A", "cyl.A").connect("valve.B", "cyl.B").connect("cyl.rod", "load.flange")
    conns = {(x.src, x.dst) for x in c.system().connections}
    assert ("valve.Q_A", "cyl.Q_A") in conns and ("cyl.p_A", "valve.p_A") in conns
    assert ("valve.kTB", "cyl.kTB") in conns and ("valve.t_Q", "cyl.t_Q") in conns
    assert not any(d == "valve.dpA_dt" for _, d in conns)           # the servovalve reads no pressure rate
    assert ("load.t_F", "cyl.t_F") in conns and ("cyl.v", "load.v") in conns
    # work port A: 13 members from the valve + p_A back; B: the same less the 5 both share (t_Q, pS, pT, p_tr,
    # orifice); the rod: 10
    assert len(conns) == 14 + 9 + 10
    # the physical connection may be written either way round
    d = _axis()
    d.connect("cyl.A", "valve.A").connect("cyl.B", "valve.B").connect("load.flange", "cyl.rod")
    assert {(x.src, x.dst) for x in d.system().connections} == conns


def test_crossed_work_ports_reverse_the_actuator():
    c = _axis()
    c.connect("valve.A", "cyl.B").connect("valve.B", "cyl.A").connect("cyl.rod", "load.flange")
    conns = {(x.src, x.dst) for x in c.system().connections}
    assert ("valve.Q_A", "cyl.Q_B") in conns and ("cyl.p_B", "valve.p_A") in conns
    assert ("valve.kSA", "cyl.kSB") in conns


@pytest.mark.parametrize("connections, message", [
    (["valve.A -> load.flange"], "valve.A is a hydraulic port (valve), load.flange a translational port"),
    (["valve.A -> valve.B"], "connects part 'valve' to itself"),
    (["cyl.y -> valve.Q"], "has no port or variable 'Q'"),
    (["pump.A -> cyl.A"], "unknown part 'pump'"),
    (["valve.x_v -> cyl.y"], "valve.x_v and cyl.y are both outputs; connect an output to an input"),
    (["cyl.F -> valve.u"], "unit mismatch: cyl.F is in N, valve.u in V"),
    (["valve.A -> cyl.A", "valve.B -> cyl.B", "cyl.rod -> load.flange", "valve.Q_L -> cyl.Q_A"],
     "cyl.Q_A is driven twice: by valve.A -> cyl.A and by valve.Q_L -> cyl.Q_A"),
    (["valve.A -> cyl.A", "cyl.rod -> load.flange"],
     "valve.B (Servovalve work port B: flow to and pressure from chamber B) is left open; connect it, e.g. "
     "'valve.B -> cyl.B'"),
    (["valve.A -> cyl.A", "valve.B -> cyl.B"], "load.flange (TranslationalLoad: attached to an actuator's rod) is "
                                                "left open"),
])
def test_a_wrong_connection_is_one_line_naming_the_ports(connections, message):
    c = _axis()
    for text in connections:
        c.connect(*(s.strip() for s in text.split("->")))
    with pytest.raises(CircuitError) as info:
        c.system()
    text = str(info.value)
    assert message in text and "\n" not in text
    assert isinstance(info.value, ScenarioError)


def test_a_signal_written_backwards_says_how_to_write_it():
    c = Circuit("x").add("ctl", "PIDController").add("valve", "Servovalve")
    c.connect("valve.u", "ctl.u")
    with pytest.raises(CircuitError, match=r"write it ctl.u -> valve.u"):
        c.expand(c.connections[0])


def test_two_valves_on_one_chamber_are_refused():
    c = _axis().add("valve2", "Servovalve")
    for t in ("valve.A cyl.A", "valve2.A cyl.A", "valve.B cyl.B", "cyl.rod load.flange"):
        c.connect(*t.split())
    with pytest.raises(CircuitError, match="cyl.Q_A is driven twice: by valve.A -> cyl.A and by valve2.A -> cyl.A"):
        c.system()


@pytest.mark.parametrize("name, order", [
    ("cho_open_loop", [["valve", "load"], ["cylinder"]]),
    ("cho_force_loop", [["controller"], ["valve", "load"], ["cylinder"]]),
    ("kim_open_loop", [["servovalve"], ["motor", "load"]]),
    ("kim_velocity_loop", [["controller"], ["servovalve"], ["motor", "load"]]),
])
def test_the_step_order_puts_valves_and_timed_loads_before_what_they_feed(name, order):
    assert load_circuit(name).order() == order


def test_sources_step_last_and_controllers_first():
    c = Circuit("x").add("src", "SignalSource").add("ctl", "PIDController").add("valve", "Servovalve")
    c.add("motor", "GearMotor").add("load", "RotationalLoad")
    for t in ("src.y ctl.r", "ctl.u valve.u", "valve.A motor.A", "valve.B motor.B", "motor.shaft load.flange",
              "motor.omega ctl.y"):
        c.connect(*t.split())
    assert c.order() == [["ctl"], ["valve"], ["motor", "load"], ["src"]]


@pytest.mark.parametrize("text, message", [
    ('connections = ["a.A -> b.A"]', "no [parts] table"),
    ('[parts]\nv = 3', "parts.v must be an FMU name"),
    ('[parts]\nv = "Pump"', "unknown FMU 'Pump'"),
    ('[parts]\nv = { fmu = "Servovalve", supply_pressure = "high" }', "parts.v.supply_pressure = 'high' is not a number"),
    ('connections = ["a.A = b.A"]\n[parts]\na = "Servovalve"', "is not \"part.port -> part.port\""),
    ('colour = 1\n[parts]\na = "SignalSource"', "unknown keys ['colour']"),
])
def test_circuit_files_refuse_bad_input(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(CircuitError, match=message.replace("[", r"\[").replace("(", r"\(")):
        Circuit.read(p)


def test_an_undriven_command_is_refused_before_any_fmu_is_loaded():
    c = _axis()
    for t in ("valve.A cyl.A", "valve.B cyl.B", "cyl.rod load.flange"):
        c.connect(*t.split())
    with pytest.raises(ScenarioError, match=r"valve.u \(Servovalve: VCCS command\) is not driven"):
        c.scenario(0.1, 1e-4)
    sc = c.scenario(0.1, 1e-4, inputs={"valve.u": {"type": "step", "time": 0.0, "final": 1.0}}, outputs=["cyl.y"])
    assert sc.experiment.order == [["valve", "load"], ["cyl"]]
    assert sc.ports[("valve.Q_A", "cyl.Q_A")] == "valve.A -> cyl.A"


def test_a_part_takes_its_parameters_from_a_parameter_file():
    with pytest.raises(CircuitError, match=r"part valve: cho2001.toml \[pressure_valve\] discharge_coefficient: no such"):
        Circuit("x").add("valve", "Servovalve", "cho2001", "pressure_valve")
    with pytest.raises(CircuitError, match="part valve: Servovalve has no parameter 'gain'"):
        Circuit("x").add("valve", "Servovalve", gain=1.0)
    c = Circuit("x").add("valve", "Servovalve", "kim1992", time_constant=5e-3)
    assert c.parts["valve"].parameters["supply_pressure"] == 7.0e6
    assert c.parts["valve"].parameters["time_constant"] == 5e-3


@pytest.mark.parametrize("coupling, left_out", [
    ("zoh", {"dQA_dpA", "dQA_dt", "t_Q", "kSA", "orifice", "k_load", "dF_dt", "t_F"}),
    ("value+point+slope", {"dQA_dt", "t_Q", "kSA", "orifice", "dF_dt", "t_F"}),
    ("value+point+slope+rate+time", {"kSA", "dkSA_dt", "pS", "orifice"}),
    ("interface_jacobian", set()),
])
def test_a_coupling_names_the_member_categories_it_connects(coupling, left_out):
    from components.registry import CATEGORIES, coupling_categories, inputs_in

    dropped = inputs_in("Cylinder", set(CATEGORIES) - coupling_categories(coupling))
    assert left_out <= dropped
    assert not dropped & {"Q_A", "p_A_lin", "F_load", "y_lin", "m_load"}
    if coupling == "interface_jacobian":
        assert dropped == frozenset()


def test_an_unknown_coupling_is_refused_with_the_valid_ones():
    from components.registry import coupling_categories

    with pytest.raises(ValueError, match="value always"):
        coupling_categories("slope+rate")
