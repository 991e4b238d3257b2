"""The compiled kernels (components/native/kernels.c) against the plain Python forms, to the last bit.

The kernel is compiled here as build_fmus.py compiles it into every FMU; each case draws a random state,
ports (both in orifice form, both linear, one of each; edges opening and closing within the step) and load,
steps the Python form (``GearMotor.step`` and the adapter's end-of-step pressure rates) and the kernel, and
every float must be equal.  A step beyond the sub-step limit is declined by the kernel (the Python form raises).
"""
from __future__ import annotations

import random
import struct

import pytest

from components.adapters.kernels import GearMotorKernel, library
from components.gear_motor import GearMotor, default_parameters
from components.integrators import SubstepLimitError
from components.interfaces import FlowPort, RotationalLoadPort

build_fmus = pytest.importorskip("build_fmus")


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    if build_fmus.find_compiler() is None:
        pytest.skip("no C compiler")
    out = build_fmus.compile_kernels(tmp_path_factory.mktemp("kernels") / "kernels.so")
    return library(str(out))


def _port(rng: random.Random, orifice: bool, tau: float) -> FlowPort:
    k = rng.uniform(-2e-8, 2e-8)
    return FlowPort(q=rng.uniform(-2e-4, 2e-4), dq_dp=-rng.uniform(0, 1e-10), p_lin=rng.uniform(0, 7e6),
                    dq_dt=rng.uniform(-0.5, 0.5), tau_lin=tau, k_s=k, dks_dt=rng.uniform(-1e-4, 1e-4),
                    p_s=7e6, k_t=-k, dkt_dt=rng.uniform(-1e-4, 1e-4), p_t=rng.choice([0.0, 2e5]),
                    p_tr=rng.choice([1e4, 5e4]), orifice=1.0 if orifice else 0.0)


def _fields(q: FlowPort) -> tuple:
    return (q.q, q.dq_dp, q.p_lin, q.dq_dt, q.k_s, q.dks_dt, q.p_s, q.k_t, q.dkt_dt, q.p_t, q.p_tr, q.orifice)


def _bits(values) -> bytes:
    return struct.pack(f"{len(values)}d", *values)


@pytest.mark.parametrize("forms", [(True, True), (False, False), (True, False), (False, True)])
def test_gear_motor_kernel_gives_the_python_floats(lib, forms):
    rng = random.Random(hash(forms) & 0xFFFF)
    for case in range(300):
        tc = rng.choice([0.0, 0.117])
        motor = GearMotor(default_parameters(coulomb_friction=tc, max_internal_step=rng.choice([1e-4, 2e-5])))
        kernel = GearMotorKernel(lib, motor)
        h = rng.choice([1e-4, 5e-5, 1e-3])
        tau = rng.choice([0.0, h, 0.3 * h])
        x = [rng.uniform(-80, 80), rng.uniform(0, 7e6), rng.uniform(0, 7e6), rng.uniform(-3, 3)]
        qa, qb = _port(rng, forms[0], tau), _port(rng, forms[1], tau)
        load = RotationalLoadPort(rng.uniform(-2, 2), rng.uniform(0, 0.01), rng.uniform(0, 0.02), rng.uniform(-80, 80))
        f = motor.derivative_function(qa, qb, load)
        want_x = motor.step(x, h, qa, qb, load, f=f)
        _, dpa, dpb = f(want_x[0], want_x[1], want_x[2], h)
        got = kernel.step(h, tau, x, _fields(qa), _fields(qb), (load.torque, load.damping, load.inertia,
                                                                   load.omega_lin))
        assert got is not None
        got_x, got_dpa, got_dpb = got
        assert _bits(got_x + [got_dpa, got_dpb]) == _bits(want_x + [dpa, dpb]), \
            f"case {case}: {got_x + [got_dpa, got_dpb]} vs {want_x + [dpa, dpb]}"


def test_gear_motor_kernel_declines_a_step_beyond_the_substep_limit(lib):
    motor = GearMotor(default_parameters(max_internal_step=1e-9))
    kernel = GearMotorKernel(lib, motor)
    rng = random.Random(1)
    qa, qb = _port(rng, True, 0.0), _port(rng, True, 0.0)
    load = RotationalLoadPort(0.0, 0.0, 0.0, 0.0)
    with pytest.raises(SubstepLimitError):
        motor.step([0.0, 3e6, 3e6, 0.0], 1.0, qa, qb, load)
    assert kernel.step(1.0, 0.0, [0.0, 3e6, 3e6, 0.0], _fields(qa), _fields(qb), (0.0, 0.0, 0.0, 0.0)) is None


def _stepped(name, lib, monkeypatch, use_kernel: bool, seed: int) -> list[bytes]:
    """An adapter of ``name`` (from the source tree) stepped with random inputs, with or without its kernel:
    the bits of every output after every step."""
    import importlib

    from tests.fmu.fmu_inputs import INPUTS

    module = importlib.import_module(f"components.adapters.{name}")
    monkeypatch.setattr(module, "library", (lambda: lib) if use_kernel else (lambda: None))
    cls = getattr(module, name)
    slave = cls(instance_name="k", resources=None)
    rng = random.Random(seed)
    for k, v in INPUTS[name].items():
        setattr(slave, k, v)
    slave.enter_initialization_mode()
    slave.exit_initialization_mode()
    inputs = [v.name for v in cls.INPUTS]
    names = [v.name for v in cls.OUTPUTS]
    out, t = [], 0.0
    for step in range(200):
        for k in rng.sample(inputs, k=min(3, len(inputs))):
            base = getattr(slave, k)
            setattr(slave, k, base * rng.uniform(0.5, 1.5) + (rng.uniform(-1e6, 1e6) if k in ("p_A", "p_B") else 0.0))
        if name == "Servovalve":
            slave.u = rng.uniform(-5, 5)
        if name == "ProportionalValve":
            slave.v_i = rng.uniform(0, 10)
        h = 1e-4 if step % 7 else 5e-5        # a second step size: a second discretisation
        slave.do_step(t, h)
        t += h
        out.append(_bits([getattr(slave, n) for n in names]))
    return out


@pytest.mark.parametrize("name", ["GearMotor", "Servovalve", "ProportionalValve"])
def test_adapters_with_their_kernels_publish_the_python_outputs(lib, monkeypatch, name):
    with_kernel = _stepped(name, lib, monkeypatch, True, 5)
    without = _stepped(name, lib, monkeypatch, False, 5)
    assert with_kernel == without
