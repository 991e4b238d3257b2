"""The compiled kernels of ``components/native/kernels.c`` for the adapters.

``build_fmus.py`` compiles that file into each FMU's package as :data:`KERNELS_FILE`; an adapter steps its
physics with a kernel when the file is there and with the plain Python form of :mod:`components` when it is
not (a build without a C compiler, not Linux, ``HYDROSERVO_KERNELS=0``) or when the kernel declines a step
(the Python form then raises with its own message).  A kernel gives the Python form's floats to the last bit
(tests/physics/kernels_test.py).
"""
from __future__ import annotations

import ctypes
import os
import struct

from ..gear_motor import RK4_STEP_LIMIT
from ..integrators import MAX_SUBSTEPS
from ..servovalve import SQRT2

#: the compiled kernels in an FMU's package
KERNELS_FILE = "kernels.so"
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_LIBS: dict[str, ctypes.PyDLL | None] = {}
_DOUBLES = ctypes.POINTER(ctypes.c_double)

#: hs_gear_motor_step's inputs (kernels.c: I_COUNT) and outputs (O_COUNT)
MOTOR_INPUTS, MOTOR_OUTPUTS = 2 + 4 + 12 + 12 + 4, 7


def library(path: str | None = None) -> ctypes.CDLL | None:
    """The kernels of this package (or of ``path``), loaded once; None if absent or switched off."""
    path = path or os.path.join(_PACKAGE_DIR, KERNELS_FILE)
    if os.environ.get("HYDROSERVO_KERNELS", "") == "0":
        return None
    if path not in _LIBS:
        lib = None
        if os.path.exists(path):
            try:
                # PyDLL: called with the GIL held, as the master's compiled loop (scenarios/steploop.py): a
                # kernel takes 1-3 us, and releasing the GIL around it invites a hand-off to any other thread
                # of the host (a Dask worker's event loop: that made every FMU call 50 % slower, docs/studies.md)
                lib = ctypes.PyDLL(path)
                for name in ("hs_gear_motor_step", "hs_servovalve_step", "hs_pressure_valve_step",
                             "hs_cylinder_step", "hs_cylinder_outputs"):
                    fn = getattr(lib, name)
                    fn.restype, fn.argtypes = ctypes.c_int, [_DOUBLES, _DOUBLES, _DOUBLES]
                lib.hs_expm6.restype, lib.hs_expm6.argtypes = ctypes.c_int, [_DOUBLES, _DOUBLES]
            except (OSError, AttributeError):
                lib = None
        _LIBS[path] = lib
    return _LIBS[path]


def kernel_of(slave, kernel_class):
    """The kernel of ``slave``'s physics object: made once and kept on the adapter (``_kernel``), made again
    when the physics was built anew (an initialisation or a restored state); False without the library."""
    kernel = slave.__dict__.get("_kernel")
    if kernel is None or (kernel and kernel.physics is not slave.physics):
        lib = library()
        kernel = slave._kernel = kernel_class(lib, slave.physics) if lib is not None else False
    return kernel


class GearMotorKernel:
    """``hs_gear_motor_step`` for one :class:`components.gear_motor.GearMotor`: its constants packed once, the
    step's inputs packed into one buffer per call."""

    def __init__(self, lib: ctypes.CDLL, physics):
        self.physics = physics
        m = physics
        constants = (m.dm, m.kp, m.kc, m.jm, m.b0, m.b1, m.b2, m.tc, m.ws, m.c0, m.c1, m.n, m.pr, m.h_max,
                     RK4_STEP_LIMIT, float(MAX_SUBSTEPS))
        self.constants = (ctypes.c_double * len(constants))(*constants)
        self.inputs = (ctypes.c_double * MOTOR_INPUTS)()
        self.outputs = (ctypes.c_double * MOTOR_OUTPUTS)()
        self.pack = struct.Struct(f"={MOTOR_INPUTS}d").pack_into
        self.fn = lib.hs_gear_motor_step

    def step(self, h: float, tau_lin: float, x, port_a: tuple, port_b: tuple, load: tuple):
        """``(state, dp_A/dt, dp_B/dt)`` after a step of ``h`` (ports as FlowPort's fields without
        ``tau_lin``, the load as RotationalLoadPort's), or None: the Python form must take this step."""
        self.pack(self.inputs, 0, h, tau_lin, *x, *port_a, *port_b, *load)
        if self.fn(self.constants, self.inputs, self.outputs) != 0:
            return None
        w, pa, pb, th, dpa, dpb, _ = self.outputs
        return [w, pa, pb, th], dpa, dpb


#: what both valves publish for their work ports A and B (the adapters' _publish), in the kernels' order
VALVE_PORT_NAMES = ("Q_A", "Q_B", "dQA_dpA", "dQB_dpB", "p_A_lin", "p_B_lin", "dQA_dt", "dQB_dt", "Q_L", "kSA",
                    "dkSA_dt", "kTA", "dkTA_dt", "pS", "pT", "p_tr", "orifice", "kSB", "dkSB_dt", "kTB", "dkTB_dt")


class _PublishingKernel:
    """A kernel that returns an adapter's attributes: constants packed once, the inputs packed per call, the
    outputs unpacked as (name, value) pairs in :data:`NAMES` order (kernels.c: the ``*O_*`` enums)."""

    FUNCTION = ""
    NAMES: tuple[str, ...] = ()
    N_INPUTS = 0

    def __init__(self, lib: ctypes.CDLL, physics, constants: tuple[float, ...]):
        self.physics = physics
        self.constants = (ctypes.c_double * len(constants))(*constants)
        self.inputs = (ctypes.c_double * self.N_INPUTS)()
        self.outputs = (ctypes.c_double * len(self.NAMES))()
        self.pack = struct.Struct(f"={self.N_INPUTS}d").pack_into
        self.unpack = struct.Struct(f"={len(self.NAMES)}d").unpack_from
        self.fn = getattr(lib, self.FUNCTION)

    def _call(self, *values: float):
        self.pack(self.inputs, 0, *values)
        self.fn(self.constants, self.inputs, self.outputs)
        return zip(self.NAMES, self.unpack(self.outputs))


class ServovalveKernel(_PublishingKernel):
    """``hs_servovalve_step`` for one :class:`components.servovalve.Servovalve`: the spool's step and the ports
    at the new spool, as the adapter publishes them (:data:`NAMES`: the adapter's attributes, in order)."""

    FUNCTION = "hs_servovalve_step"
    NAMES = ("spool", "x_v") + VALVE_PORT_NAMES
    N_INPUTS = 6

    def __init__(self, lib: ctypes.CDLL, physics):
        v = physics
        super().__init__(lib, physics, (v.tau, v.kvc, v.c, v.ps, v.pt, v.p_tr_edge, SQRT2))

    def step(self, spool: float, u: float, du_dt: float, h: float, p_a: float, p_b: float):
        """The adapter's attributes after a step of ``h`` from ``spool`` (``t_Q`` apart), as (name, value)
        pairs."""
        return self._call(spool, u, du_dt, h, p_a, p_b)


class PressureValveKernel(_PublishingKernel):
    """``hs_pressure_valve_step`` for one :class:`components.pressure_valve.ProportionalPressureValve`: the
    spool's step with the discretisation the Python form keeps per step size, then the flows and ports at the
    new spool as the adapter publishes them (:data:`NAMES`; ``spool`` and ``t_Q`` apart)."""

    FUNCTION = "hs_pressure_valve_step"
    NAMES = ("x_s", "v_s") + VALVE_PORT_NAMES
    N_INPUTS = 16

    def __init__(self, lib: ctypes.CDLL, physics):
        v = physics
        super().__init__(lib, physics, (v.k_f, v.a_r, v.k_orifice, v.u, v.ps, v.pt, v.p_tr))

    def step(self, spool, v_i: float, p_a: float, p_b: float, h: float, dp_a_dt: float, dp_b_dt: float,
             dv_i_dt: float):
        """The adapter's attributes after a step of ``h`` (ProportionalPressureValve.spool_step's arguments), as
        (name, value) pairs."""
        phi, gamma0, gamma1 = self.physics._discretisation(h)
        return self._call(*phi, *gamma0, *gamma1, *spool, v_i, p_a, p_b, dp_a_dt, dp_b_dt, dv_i_dt)


#: hs_cylinder_step's inputs (kernels.c: CI_COUNT): step size, the flow ports' tau_lin, the state, two ports,
#: the load port (TranslationalLoadPort's fields in order)
CYLINDER_INPUTS = 2 + 4 + 12 + 12 + 8


class CylinderKernel:
    """``hs_cylinder_step`` for one :class:`components.cylinder.DoubleActingCylinder`: its constants packed once,
    the step's inputs packed into one buffer per call; the new state and the adapter's outputs (:data:`NAMES`)
    come back.  Unlike the other kernels its floats are not the Python form's to the bit: the matrix
    exponential is kernels.c's own (``hs_expm6``), not scipy's (tests/physics/kernels_test.py bounds the
    difference)."""

    #: the adapter's attributes after the state, in kernels.c's CO_* order
    NAMES = ("p_A", "p_B", "p_L", "y", "v", "V_cav_A", "V_cav_B", "F", "dpA_dt", "dpB_dt")

    def __init__(self, lib: ctypes.CDLL, physics):
        self.physics = physics
        c = physics
        constants = (c.aa, c.ab, c.va0, c.vb0, c.beta, c.mp, c.bp, c.fc, c.vs, c.ci, c.stroke, c.kst, c.bst,
                     1.0 if c.cav else 0.0, c.p_vap, c.w_cav, c.h_max, float(MAX_SUBSTEPS))
        self.constants = (ctypes.c_double * len(constants))(*constants)
        self.inputs = (ctypes.c_double * CYLINDER_INPUTS)()
        self.outputs = (ctypes.c_double * (4 + len(self.NAMES) + 1))()
        self.pack = struct.Struct(f"={CYLINDER_INPUTS}d").pack_into
        self.unpack = struct.Struct(f"={4 + len(self.NAMES)}d").unpack_from
        self.fn = lib.hs_cylinder_step
        self.outputs_fn = lib.hs_cylinder_outputs

    def _run(self, fn, h, tau_q, x, port_a, port_b, load):
        self.pack(self.inputs, 0, h, tau_q, *x, *port_a, *port_b, *load)
        if fn(self.constants, self.inputs, self.outputs) != 0:
            return None
        values = self.unpack(self.outputs)
        return list(values[:4]), zip(self.NAMES, values[4:])

    def step(self, h: float, tau_q: float, x, port_a: tuple, port_b: tuple, load: tuple):
        """``(state, (name, value) pairs)`` after a step of ``h`` (ports as FlowPort's fields without
        ``tau_lin``, which is ``tau_q`` for both, the load as TranslationalLoadPort's fields), or None: the
        Python form must take this step (the sub-step limit, a value not finite, a singular Pade solve)."""
        return self._run(self.fn, h, tau_q, x, port_a, port_b, load)

    def outputs_of(self, h: float, tau_q: float, x, port_a: tuple, port_b: tuple, load: tuple):
        """What the adapter publishes of state ``x`` (the pressure rates at ``tau = h``), no step: the code
        ``step`` ends with, for the tests."""
        return self._run(self.outputs_fn, h, tau_q, x, port_a, port_b, load)
