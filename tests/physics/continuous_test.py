"""The continuous form of every FMU (components/continuous.py) against the FMU's own adapter, run in process:
the outputs it publishes after initialisation, and the rate at which its step moves its state."""
from __future__ import annotations

import importlib
import math

import numpy as np
import pytest

from components.adapters import FMU_NAMES
from components.continuous import FORMS, ProportionalValveForm
from components.parameters import ParameterSet

from ..fmu.fmu_inputs import INPUTS

SOURCE = {"kind": 3.0, "amplitude": 2.0, "frequency": 5.0, "offset": 0.5}


def _adapter(name, params=None, inputs=None):
    cls = getattr(importlib.import_module(f"components.adapters.{name}"), name)
    slave = cls(instance_name="a", resources=None)
    for k, v in {**(params or {}), **(inputs or {})}.items():
        setattr(slave, k, v)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    return cls, slave


def _form(name, cls, params=None):
    values = cls.default_values()
    values.update(params or {})
    return FORMS[name](ParameterSet(cls.PARAMETERS, values, owner="a"))


def _outputs(form, inputs, t=0.0):
    """Every output of ``form`` at ``(t, x0)`` with ``inputs`` (others at their FMU start values)."""
    x = form.x0()
    out = {}
    for g in form.groups():
        u = tuple(inputs[n] for n in g.inputs)
        out.update(zip(g.outputs, g.values(t, x, u)))
    return out


def _inputs(cls, given):
    values = {v.name: v.start for v in cls.INPUTS}
    values.update(given)
    return values


def test_every_fmu_has_a_form():
    assert sorted(FORMS) == sorted(FMU_NAMES)


@pytest.mark.parametrize("name", FMU_NAMES)
def test_outputs_are_what_the_adapter_publishes(name):
    params = SOURCE if name == "SignalSource" else {}
    cls, slave = _adapter(name, params, INPUTS[name])
    form = _form(name, cls, params)
    inputs = _inputs(cls, INPUTS[name])
    if form.sample_time is not None:        # the adapter took its first sample in initialisation
        form.sample(0.0, {n: inputs[n] for n in form.SAMPLE_INPUTS})
    out = _outputs(form, inputs)
    assert sorted(out) == sorted(v.name for v in cls.OUTPUTS)
    for var in cls.OUTPUTS:
        expected = float(getattr(slave, var.name))
        assert out[var.name] == pytest.approx(expected, rel=1e-12, abs=1e-300), var.name


def test_cylinder_reads_a_valve_port_at_its_own_pressure_as_its_fmu_does():
    """Ports from a valve evaluated at the chamber pressures (the one-ODE coupling): the form takes the flow
    values, the FMU the orifice form of the edges -- the same flow, so the same pressure rates."""
    vcls = getattr(importlib.import_module("components.adapters.ProportionalValve"), "ProportionalValve")
    valve = _form("ProportionalValve", vcls)
    x_valve = [4e-5, 1e-3]
    port = {}
    for g in valve.groups():
        u = tuple({"p_A": 3.2e6, "p_B": 3.4e6}[n] for n in g.inputs)
        port.update(zip(g.outputs, g.values(0.0, x_valve, u)))
    given = {k: port[k] for k in ("Q_A", "Q_B", "dQA_dpA", "dQB_dpB", "p_A_lin", "p_B_lin", "kSA", "kTA", "kSB", "kTB",
                                  "pS", "pT", "p_tr", "orifice")}
    params = {"initial_pressure_a": 3.2e6, "initial_pressure_b": 3.4e6}
    cls, slave = _adapter("Cylinder", params, given)
    form = _form("Cylinder", cls, params)
    out = _outputs(form, _inputs(cls, given))
    assert given["orifice"] == 1.0 and slave.orifice == 1.0
    for name in ("dpA_dt", "dpB_dt"):
        assert out[name] == pytest.approx(getattr(slave, name), rel=1e-12), name


#: a state away from rest for every FMU with states (each derivative nonzero)
STATES = {"ProportionalValve": [1e-5, 1e-3], "Cylinder": [3.4e6, 3.3e6, 1e-4, 0.01], "Servovalve": [3e-3],
          "GearMotor": [5.0, 4.0e6, 3.0e6, 0.1]}


@pytest.mark.parametrize("name", [n for n in FMU_NAMES if FORMS[n].STATES])
def test_derivatives_are_the_rate_of_the_fmu_step(name):
    """The rate of the adapter's own step from a state x1 (Richardson: 2 (x(h) - x1)/h - (x(2h) - x1)/(2h),
    the first-order terms cancel) against the form's derivatives at x1."""
    cls, _ = _adapter(name, {}, INPUTS[name])
    form = _form(name, cls)
    assert len(form.ATOL) == len(form.STATES) == len(form.x0()) == len(STATES[name])
    inputs = _inputs(cls, INPUTS[name])
    x1 = np.array(STATES[name], float)
    f = np.array(form.derivatives(0.0, list(x1), tuple(inputs[n] for n in form.DERIVATIVE_INPUTS)), float)
    assert np.all(f != 0.0)
    h, rates = 1e-9, []
    for step in (h, 2 * h):
        _, slave = _adapter(name, {}, INPUTS[name])
        assert np.array_equal(np.array(form.x0(), float), np.array(slave.internal_state(), float))
        slave.restore_internal(list(x1))
        slave.do_step(0.0, step)
        rates.append((np.array(slave.internal_state(), float) - x1) / step)
    rate = 2 * rates[0] - rates[1]
    for i, state in enumerate(form.STATES):
        assert rate[i] == pytest.approx(f[i], rel=1e-5), state


def test_valve_flow_at_its_pressure_is_its_orifice_form():
    """The premise of the one-ODE port shortcut: a valve's published edges give, at the pressure the flow was
    evaluated at, the valve's own flow (both valves' ports, components.interfaces.FlowPort.flow)."""
    from components.interfaces import FlowPort

    vcls = getattr(importlib.import_module("components.adapters.ProportionalValve"), "ProportionalValve")
    valve: ProportionalValveForm = _form("ProportionalValve", vcls)
    for x_s in (-3e-4, -1e-4, 0.0, 5e-5, 2.5e-4):
        for p_a, p_b in ((3.3e6, 3.3e6), (6.6e6, 1e3), (-5e4, 2e6)):
            qa, qb = valve.physics.ports(x_s, 0.0, p_a, p_b)
            for q, p in ((qa, p_a), (qb, p_b)):
                assert q.flow(p, 0.0) == pytest.approx(q.q, rel=1e-12, abs=1e-18)
                assert FlowPort(q.q).flow(p, 0.0) == q.q
    scls = getattr(importlib.import_module("components.adapters.Servovalve"), "Servovalve")
    servo = _form("Servovalve", scls)
    for x_v in (-0.01, 0.0, 0.004):
        for p_a, p_b in ((3.5e6, 3.5e6), (6.9e6, 1e3), (-5e4, 2e6), (8e6, 0.0)):
            qa, qb = servo.physics.ports(x_v, 1.0, p_a, p_b)
            for q, p in ((qa, p_a), (qb, p_b)):
                assert q.flow(p, 0.0) == pytest.approx(q.q, rel=1e-12, abs=1e-18)


def test_source_events_are_its_switching_instants():
    from components.continuous import signal_events

    assert signal_events("step", {"time": 0.2, "initial": 0, "final": 1}) == [0.2]
    assert signal_events("ramp", {"start": 0.1, "stop": 0.3, "initial": 0, "rate": 1}) == [0.1, 0.3]
    assert signal_events("ramp", {"start": 0.1, "stop": math.inf, "initial": 0, "rate": 1}) == [0.1]
    assert signal_events("constant", {"value": 1.0}) == []
    assert signal_events("table", {"times": [0.0, 0.5], "values": [0, 1]}) == [0.0, 0.5]
