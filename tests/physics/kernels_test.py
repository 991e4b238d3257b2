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
    from components.adapters import kernels

    monkeypatch.setattr(kernels, "library", (lambda: lib) if use_kernel else (lambda: None))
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
    assert bool(slave.__dict__.get("_kernel")) == use_kernel, "the step did not take the path under test"
    return out


@pytest.mark.parametrize("name", ["GearMotor", "Servovalve", "ProportionalValve"])
def test_adapters_with_their_kernels_publish_the_python_outputs(lib, monkeypatch, name):
    with_kernel = _stepped(name, lib, monkeypatch, True, 5)
    without = _stepped(name, lib, monkeypatch, False, 5)
    assert with_kernel == without


# --- the cylinder: its exponential is the kernel's own, so the step is compared to a tolerance -------------
def _cylinder_case(rng: random.Random, cavitation: bool):
    from components.cylinder import DoubleActingCylinder, default_parameters as cylinder_parameters
    from components.interfaces import TranslationalLoadPort

    cyl = DoubleActingCylinder(cylinder_parameters(
        cavitation=1.0 if cavitation else 0.0, internal_leakage=rng.choice([0.0, 1e-13]),
        max_internal_step=rng.choice([1e-4, 2.5e-5])))
    h = rng.choice([1e-4, 5e-5, 2e-4])
    tau_q, tau_f = rng.choice([0.0, h]), rng.choice([0.0, h])
    low = -2e5 if cavitation else 0.0
    # a fifth of the cases beyond an end stop (the penalty spring-damper's branch)
    y = rng.uniform(-0.9, 0.9) if rng.random() < 0.8 else rng.choice([-1.0, 1.0]) * rng.uniform(1.0, 1.05)
    x = [rng.uniform(low, 7e6), rng.uniform(low, 7e6), y * cyl.stroke, rng.uniform(-0.05, 0.05)]
    forms = rng.choice([(True, True), (False, False), (True, False)])
    qa, qb = _port(rng, forms[0], tau_q), _port(rng, forms[1], tau_q)
    load = TranslationalLoadPort(rng.uniform(-2e3, 2e3), rng.choice([0.0, 1e6, 5e7]), rng.uniform(0, 2e3),
                                 rng.uniform(0, 20), x[2] + rng.uniform(-1e-4, 1e-4), x[3], rng.uniform(-1e5, 1e5),
                                 tau_f)
    fields = (load.force, load.stiffness, load.damping, load.mass, load.y_lin, load.v_lin, load.dforce_dt, tau_f)
    return cyl, h, tau_q, x, qa, qb, load, fields


def _cylinder_published(cyl, x, h, qa, qb, load) -> list[float]:
    """What the Cylinder adapter's _publish computes of state ``x`` (the Python form)."""
    pa, pb = cyl.pressures(x)
    return [pa, pb, pa - pb, x[2], x[3], *cyl.cavity_volumes(x), cyl.actuator_force(x),
            *cyl.pressure_rates(x, h, qa, qb, load)]


@pytest.mark.parametrize("cavitation", [False, True])
def test_cylinder_kernel_publishes_the_python_floats_of_a_state(lib, cavitation):
    from components.adapters.kernels import CylinderKernel

    rng = random.Random(7 + cavitation)
    for case in range(400):
        cyl, h, tau_q, x, qa, qb, load, fields = _cylinder_case(rng, cavitation)
        kernel = CylinderKernel(lib, cyl)
        state, named = kernel.outputs_of(h, tau_q, x, _fields(qa), _fields(qb), fields)
        got = [v for _, v in named]
        assert state == x
        assert _bits(got) == _bits(_cylinder_published(cyl, x, h, qa, qb, load)), f"case {case}"


def _expm6(lib, a):
    import ctypes

    import numpy as np

    a = np.ascontiguousarray(a, dtype=float)
    out = np.empty((6, 6))
    d = ctypes.POINTER(ctypes.c_double)
    assert lib.hs_expm6(a.ctypes.data_as(d), out.ctypes.data_as(d)) == 0
    return out


@pytest.mark.parametrize("scale", [1e-4, 1e-2, 0.3, 1.0, 5.0, 30.0])
def test_expm6_against_the_exponential_of_a_symmetric_matrix(lib, scale):
    """exp(Q diag(l) Q^T) = Q diag(exp(l)) Q^T: a closed form independent of either Pade code."""
    import numpy as np

    rng = np.random.default_rng(int(scale * 1e4))
    worst = 0.0
    for _ in range(200):
        q, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        lam = rng.normal(size=6) * scale
        a = (q * lam) @ q.T
        want = (q * np.exp(lam)) @ q.T
        worst = max(worst, np.linalg.norm(_expm6(lib, a) - want) / np.linalg.norm(want))
    assert worst < 50 * np.finfo(float).eps * max(1.0, scale)


def test_expm6_on_the_cylinders_own_matrices_against_50_digits(lib):
    """The augmented matrices the cylinder's step builds (Jacobians from DoubleActingCylinder.rhs on random
    states, ports and loads; they mix Pa, m and m/s): the last column, the step's increment, against mpmath's
    exponential at 50 digits: the kernel's own Pade is at least as accurate as scipy.linalg.expm, which the
    Python form calls (its median and its worst error are no larger), and within 2e-11 of the step."""
    import numpy as np
    from scipy.linalg import expm

    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 50
    rng = random.Random(11)
    errors, errors_scipy = [], []
    for case in range(250):
        cyl, h, tau_q, x, qa, qb, load, _ = _cylinder_case(rng, rng.random() < 0.5)
        f, j = cyl.rhs(np.array(x), 0.0, qa, qb, load)
        dt = min(h, cyl.h_max)
        aug = np.zeros((6, 6))
        aug[:5, :5] = j * dt
        aug[:5, 5] = f * dt
        exact = np.array(mp.expm(mp.matrix(aug.tolist())).tolist(), dtype=float)[:5, 5]
        scale = np.abs(exact) + np.abs(aug[:5, 5]) + 1e-300
        err = float(np.max(np.abs(_expm6(lib, aug)[:5, 5] - exact) / scale))
        err_scipy = float(np.max(np.abs(expm(aug)[:5, 5] - exact) / scale))
        errors.append(err)
        errors_scipy.append(err_scipy)
    # measured: kernel median 1.7e-15, worst 7.1e-12; scipy median 2.1e-13, worst 9.2e-11
    assert np.median(errors) <= np.median(errors_scipy) and max(errors) <= max(errors_scipy)
    assert max(errors) < 2e-11, (max(errors), max(errors_scipy))


def test_cylinder_kernel_step_is_the_exponential_of_its_matrix_to_50_digits(lib):
    """The kernel's step balances the augmented matrix (powers of two, exact) before its exponential: one
    sub-step's increment against mpmath's exponential of the same matrix at 50 digits, in the units of each
    state's own scale (the pressures' range, the stroke, 0.1 m/s); measured: worst 3.3e-15, where the Python
    form's unbalanced scipy.linalg.expm is off by up to 4.7e-13 (about 21 squarings at a norm of 8e6)."""
    import numpy as np
    from scipy.linalg import expm

    from components.adapters.kernels import CylinderKernel

    mp = pytest.importorskip("mpmath")
    mp.mp.dps = 50
    rng = random.Random(12)
    worst = worst_scipy = 0.0
    cases = 0
    while cases < 150:
        cyl, h, tau_q, x, qa, qb, load, fields = _cylinder_case(rng, rng.random() < 0.5)
        if h > cyl.h_max:
            continue                     # one sub-step: its matrix is the one built below
        cases += 1
        f, j = cyl.rhs(np.array(x), 0.0, qa, qb, load)
        aug = np.zeros((6, 6))
        aug[:5, :5] = j * h
        aug[:5, 5] = f * h
        exact = np.array(mp.expm(mp.matrix(aug.tolist())).tolist(), dtype=float)[:4, 5]
        got, _ = CylinderKernel(lib, cyl).step(h, tau_q, x, _fields(qa), _fields(qb), fields)
        scales = np.array((7e6, 7e6, cyl.stroke, 0.1))
        want = np.array(x) + exact
        worst = max(worst, float(np.max(np.abs(np.array(got) - want) / scales)))
        worst_scipy = max(worst_scipy, float(np.max(np.abs(np.array(x) + expm(aug)[:4, 5] - want) / scales)))
    assert worst <= worst_scipy and worst < 2e-14, (worst, worst_scipy)


@pytest.mark.parametrize("cavitation", [False, True])
def test_cylinder_kernel_steps_as_the_python_form(lib, cavitation):
    from components.adapters.kernels import CylinderKernel

    rng = random.Random(21 + cavitation)
    worst = 0.0
    for case in range(300):
        cyl, h, tau_q, x, qa, qb, load, fields = _cylinder_case(rng, cavitation)
        want = [float(c) for c in cyl.step(x, h, qa, qb, load)]
        got, named = CylinderKernel(lib, cyl).step(h, tau_q, x, _fields(qa), _fields(qb), fields)
        # each state against its own scale: the pressures' range, the stroke, a velocity of 0.1 m/s
        scales = (7e6, 7e6, cyl.stroke, 0.1)
        worst = max(worst, max(abs(g - w) / s for g, w, s in zip(got, want, scales)))
        assert _bits([v for _, v in named]) == _bits(_cylinder_published(cyl, got, h, qa, qb, load))
    assert worst < 1e-11, worst          # measured: 1.4e-12 and 3.8e-12: the Python form's own error


def test_cylinder_kernel_declines_a_step_beyond_the_substep_limit(lib):
    from components.adapters.kernels import CylinderKernel

    rng = random.Random(3)
    cyl, h, tau_q, x, qa, qb, load, fields = _cylinder_case(rng, False)
    cyl.h_max = 1e-9
    with pytest.raises(SubstepLimitError):
        cyl.step(x, 1.0, qa, qb, load)
    assert CylinderKernel(lib, cyl).step(1.0, tau_q, x, _fields(qa), _fields(qb), fields) is None


def _stepped_floats(name, lib, monkeypatch, use_kernel: bool, seed: int) -> list[list[float]]:
    """:func:`_stepped` for an adapter whose kernel is compared to a tolerance: the outputs as floats."""
    return [list(struct.unpack(f"{len(b) // 8}d", b)) for b in _stepped(name, lib, monkeypatch, use_kernel, seed)]


def test_cylinder_adapter_with_its_kernel_publishes_the_python_outputs(lib, monkeypatch):
    import numpy as np

    with_kernel = np.array(_stepped_floats("Cylinder", lib, monkeypatch, True, 5))
    without = np.array(_stepped_floats("Cylinder", lib, monkeypatch, False, 5))
    span = np.ptp(without, axis=0) + np.abs(without).max(axis=0) * 1e-3 + 1e-30
    assert np.max(np.abs(with_kernel - without) / span) < 1e-9
