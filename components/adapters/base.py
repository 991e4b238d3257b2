"""Thin pythonfmu/pythonfmu3 adapter base shared by every FMU of the project.

One adapter makes both editions: in an FMI 2.0 build the base derives from pythonfmu's ``Fmi2Slave``, in an
FMI 3.0 build (a bundle with the :data:`FMI3_MARKER` file) from pythonfmu3's ``Fmi3Slave``, with the same
variables, units, limits and behaviour; FMI 3.0 adds its independent variable (:meth:`independent_name`).

An adapter declares its variables as data (:class:`Var` tuples and the
component's :class:`~components.parameters.ParamSpec` list), builds the physics
object of :mod:`components` at the end of initialisation, and moves it forward
in :meth:`HydroSlave.advance`.  Everything pythonfmu 0.7 lacks is handled here
or in ``build_fmus.py``:

* every variable gets unit, description, limits and start value (written into
  modelDescription.xml by ``build_fmus.py`` from :meth:`HydroSlave.variable_table`);
* outputs are ``initial="calculated"`` and ModelStructure lists them with
  their true dependencies (none: outputs are computed at the end of each step) and InitialUnknowns;
* get/set FMU state includes the physics state that is not a registered
  variable (integrator and controller memory), restored exactly; restoring a state rebuilds the physics
  object from the state's parameter values, so a state carries everything that shapes the next step;
* outputs read in initialisation mode are those the FMU will hold right after
  ``exitInitializationMode`` given the parameters and inputs set so far (the physics is built
  provisionally from them; a host that copies outputs to inputs before the FMUs leave initialisation,
  as FMPy's container does, sees the true start values);
* bad parameters are refused at initialisation, NaN/Inf inputs at doStep, each
  with an error log message naming the variable, the value and the unit; with the
  guard layer in front (components/native/fmi2_guard.c, fmi3_guard.c) the call then returns
  fmi2Error/fmi3Error, without it (non-Linux builds) the adapter raises and pythonfmu
  returns fmi2Fatal (an FMI 3.0 step returns fmi3Error itself).
"""
from __future__ import annotations

import ctypes
import json
import math
import operator
import os
import struct
import warnings
from typing import Any

import numpy as np

#: file in the bundled package that makes it an FMI 3.0 build: the adapters then derive from pythonfmu3's
#: runtime bundled beside it (``_pythonfmu3``); without it (FMI 2.0 builds, the source tree) from pythonfmu's
FMI3_MARKER = "hydroservo_fmi3"
_PACKAGE_DIR = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FMI_VERSION = 3 if os.path.exists(os.path.join(_PACKAGE_DIR, FMI3_MARKER)) else 2

if FMI_VERSION == 3:
    try:  # inside an FMU: pythonfmu3's runtime bundled with this build
        from .._pythonfmu3 import Fmi3Causality as Causality, Fmi3Initial as Initial, Fmi3Slave as _RuntimeSlave
        from .._pythonfmu3 import Fmi3Status as Status, Fmi3StepResult, Fmi3Variability as Variability
        from .._pythonfmu3 import Float64 as _RealVariable
    except ImportError:  # build_fmus.py: pythonfmu3's builder imports the package with the installed pythonfmu3
        from pythonfmu3 import Fmi3Causality as Causality, Fmi3Initial as Initial, Fmi3Slave as _RuntimeSlave
        from pythonfmu3 import Fmi3Status as Status, Fmi3StepResult, Fmi3Variability as Variability
        from pythonfmu3 import Float64 as _RealVariable
else:
    try:  # inside an FMU: the copy of pythonfmu's runtime bundled with this build (see build_fmus.py)
        from .._pythonfmu import Fmi2Causality as Causality, Fmi2Initial as Initial, Fmi2Slave as _RuntimeSlave
        from .._pythonfmu import Fmi2Status as Status, Fmi2Variability as Variability, Real as _RealVariable
    except ImportError:  # the source tree: the installed pythonfmu
        from pythonfmu import Fmi2Causality as Causality, Fmi2Initial as Initial, Fmi2Slave as _RuntimeSlave
        from pythonfmu import Fmi2Variability as Variability, Real as _RealVariable
        from pythonfmu.enums import Fmi2Status as Status

def _fixed_instance_guid(module) -> None:
    """pythonfmu(3)'s slave draws a time-based UUID for every instance (``self.guid = uuid1()``; 1 % of a short
    run), used only when its builder writes modelDescription.xml.  In the runtime bundled into an FMU
    (never the builder's) the instances get one fixed UUID instead."""
    import uuid

    fixed = uuid.UUID(int=0)
    module.uuid1 = lambda: fixed


if __package__ and __package__.split(".")[0].startswith("hydroservo_"):    # inside an FMU (resources/hydroservo_*)
    try:
        if FMI_VERSION == 3:
            from .._pythonfmu3 import fmi3slave as _slave_module
        else:
            from .._pythonfmu import fmi2slave as _slave_module
        _fixed_instance_guid(_slave_module)
    except ImportError:
        pass

from ..parameters import ParamSpec, ParameterError, ParameterSet, paper_values
from ..registry import Var  # noqa: F401  (the adapters' variable type; the tables are in the registry)


#: the value reference of the guard's link call (``HS_LINK_VR`` in components/native/guard_common.h): a set
#: of (address, length) that hands this instance the guard's exchange block; never a variable of an FMU
LINK_VR = 2147480000
#: the block's control words after its values (guard_common.h: ``XW_PENDING``, ``XW_FRESH``, ``XW_ACK``, and
#: ``XW_STEP_FN``, ``XW_SELF``: the addresses of :func:`_direct_step` and of the instance, for the direct step;
#: ``XW_NATIVE_FN``, ``XW_NATIVE_MEM``, ``XW_PULL_FN``: the native step's function and memory, and
#: :func:`_native_pull`)
XW_PENDING, XW_FRESH, XW_ACK, XW_STEP_FN, XW_SELF, XW_NATIVE_FN, XW_NATIVE_MEM, XW_PULL_FN, XW_WORDS = range(9)
#: the native step's memory header (components/native/kernels.c: ``NM_*``): the body is current, the end of
#: the last native step, (a spare word,) where the gather map, the scatter map and the body start; the
#: header's length
NM_READY, NM_TIME, NM_GATHER, NM_SCATTER, NM_BODY, NM_HEADER = 0, 1, 3, 4, 5, 8
#: what :func:`_direct_step` adds to the step's status when the step left log messages for the guard to flush
DIRECT_FLUSH = 8


class FMUInputError(ValueError):
    """A parameter or input the FMU refuses (already logged as an error for the host)."""


#: file in the bundled package (resources/hydroservo_<hash>/) that says the fmi2Error guard layer is in
#: front of pythonfmu; read once at import, since the extraction folder may be gone later
GUARD_MARKER = "hydroservo_guard"
GUARDED = os.path.exists(os.path.join(_PACKAGE_DIR, GUARD_MARKER))


#: optional file in an FMU's resources folder with start values that replace the bundled defaults,
#: ``{"parameter": value}``: ``scenarios.tools.interop`` writes it into the FMU copies of an exported .ssp, so
#: a master that applies no parameter bindings still runs the scenario's values
START_VALUES_FILE = "start_values.json"
_START_VALUES: dict[str, dict[str, float]] = {}


def start_values(resources: str | None) -> dict[str, float]:
    """The start-value overrides of the FMU extracted at ``resources`` (read once per folder: a
    reset may come after the host deleted the folder)."""
    if not resources:
        return {}
    if resources not in _START_VALUES:
        path = os.path.join(resources, START_VALUES_FILE)
        values: dict[str, float] = {}
        if os.path.exists(path):
            with open(path) as fh:
                values = {str(k): float(v) for k, v in json.load(fh).items()}
        _START_VALUES[resources] = values
    return _START_VALUES[resources]


#: what do_step returns when the step succeeded (pythonfmu: True; pythonfmu3: a result with status ok)
_STEP_OK = Fmi3StepResult() if FMI_VERSION == 3 else True


def _direct_step(slave, current_time: float, step_size: float) -> int:
    """A step called by the guard directly (guard_common.h, "the direct step"), not through pythonfmu's
    ``doStep``: the step's FMI status (0 OK, 2 Discard, 3 Error), plus :data:`DIRECT_FLUSH` if it left
    messages in the log queue (the guard then has pythonfmu deliver them, as after any call).  An exception
    is logged as pythonfmu logs one (the step then fails with Error)."""
    try:
        result = slave.do_step(current_time, step_size)
        if FMI_VERSION == 3:
            status = int(result.status)
            status = 3 if status >= 3 else status
        else:
            status = 0 if result else 2
    except BaseException as exc:            # as pythonfmu's doStep: logged, the step fails
        import traceback

        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        slave.log(f"[doStep] {text}", Status.error)
        status = 3
    return status + (DIRECT_FLUSH if slave.log_queue else 0)


def _native_pull(slave) -> int:
    """Bring ``slave`` up to date after native steps (guard_common.h, "the native step"): its outputs from the
    exchange block, its clock and its state from the native memory.  0, or 3 if that failed: the exception is
    logged with its traceback, as :func:`_direct_step` logs one, and the guard reports the call as failed (a
    KeyboardInterrupt is then seen as one by the master, which reads the messages)."""
    try:
        unpack, offset, names = slave._x_out_names
        slave.__dict__.update(zip(names, unpack(slave._xblock, offset)))
        mem = slave._nmem
        slave.fmu_time = mem[NM_TIME]
        slave.native_take(mem, slave._nbody)
        return 0
    except BaseException as exc:        # nothing may escape into C: logged, reported by the guard
        import traceback

        text = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        try:
            slave.log(f"[native pull] {text}", Status.error)
        except BaseException:           # noqa: BLE001  (the guard still says that the pull failed)
            pass
        return 3


#: adapter class -> its pythonfmu variable table (value reference -> variable), made by its first instance:
#: registering 30-40 variables was a third of the cost of an instantiation or reset
_VARIABLES: dict[type, dict] = {}
#: adapter class -> (its shared variable table, the attribute name of each value reference)
_NAMES: dict[type, tuple] = {}
#: adapter class -> (its shared variable table, block length, :meth:`HydroSlave._link_layout`)
_LINKS: dict[type, tuple] = {}
#: (adapter class, "input" or "output") -> a function of an instance that returns those values as a tuple
_GETTERS: dict[tuple[type, str], Any] = {}
#: adapter class -> its parameters' default values (:meth:`HydroSlave.default_values`), read once
_DEFAULTS: dict[type, dict] = {}
#: adapter class -> (its shared variable table, its native function, that function's address, the memory's type,
#: the memory's first words as bytes, where the body starts, the outputs' unpacking) for :meth:`_native_link`
_NATIVE_MAPS: dict[type, tuple] = {}


class HydroSlave(_RuntimeSlave):
    """Common behaviour of the project's FMUs (not an FMU itself)."""

    author = "HydroServo FMUs contributors"
    license = "MIT"
    version = "0.1.0"

    #: parameter specifications of the wrapped component
    PARAMETERS: tuple[ParamSpec, ...] = ()
    #: (paper, section) of the parameter file that supplies the start values
    DEFAULTS: tuple[str, str] = ("", "")
    INPUTS: tuple[Var, ...] = ()
    OUTPUTS: tuple[Var, ...] = ()
    #: the physics class (or factory) built from the validated parameters
    PHYSICS: Any = None
    #: the physics computes with numpy arrays: its steps run under ``np.errstate(all="raise")`` so that an
    #: overflow is an error the host is told about, not a warning on stderr (plain-float physics raises
    #: OverflowError itself or yields inf, which the finite-output check catches; the context costs 1.4 us)
    NUMPY_PHYSICS = False
    #: the native step (components/native/kernels.c: ``hs_native_<NATIVE>``): the whole step in C, taken by the
    #: guard on the exchange block without entering Python; "" for none.  ``NATIVE_GATHER``: the variables it
    #: reads, ``NATIVE_SCATTER``: those it writes, in kernels.c's order; ``NATIVE_BODY``: the length of its
    #: constants and state, written by :meth:`native_prime` after each of the adapter's own steps
    NATIVE = ""
    NATIVE_GATHER: tuple[str, ...] = ()
    NATIVE_SCATTER: tuple[str, ...] = ()
    NATIVE_BODY = 0

    def __init__(self, **kwargs: Any):
        super().__init__(**kwargs)
        self.fmu_time = 0.0
        if FMI_VERSION == 3:
            self._fmi3_setup(from_host="logger" in kwargs)
        defaults = _DEFAULTS.get(type(self))
        if defaults is None:            # the bundled paper file's values: the same for every instance
            defaults = _DEFAULTS[type(self)] = self.default_values()
        defaults = dict(defaults)
        defaults.update({k: v for k, v in start_values(self.resources).items() if k in defaults})
        shared = _VARIABLES.get(type(self))
        if shared is not None and list(self.vars) == list(shared)[:len(self.vars)]:
            # the variable table is the same for every instance of a class: the first instance's (an instance
            # reads and writes its own attributes by name, never through a variable's getter or setter)
            for spec in self.PARAMETERS:
                setattr(self, spec.name, defaults[spec.name])
            for var in (*self.INPUTS, *self.OUTPUTS):
                setattr(self, var.name, var.start)
            self.vars = shared
        else:
            self._register_variables(defaults)
            _VARIABLES[type(self)] = self.vars
        self.physics = None
        #: between enterInitializationMode and exitInitializationMode: the physics, if any, is provisional
        self._in_init = False
        #: in initialisation mode, a parameter or input was set since the outputs were last computed
        self._init_outputs_stale = True
        self._quiet = False
        # with the C guard layer in front (build_fmus.py, Linux) an error is reported by logging it: the
        # guard turns the call into fmi2Error; raising would make pythonfmu release Python objects twice
        self.guarded = GUARDED
        #: the guard's exchange block (:meth:`_link`), or None: every value then comes through get/set calls
        self._xblock = None
        #: the native step's memory (:meth:`_native_link`), or None
        self._nmem = None

    def _register_variables(self, defaults: dict[str, float]) -> None:
        """Register the parameters, inputs and outputs with pythonfmu (the first instance of a class; later
        ones share its table, :data:`_VARIABLES`)."""
        for spec in self.PARAMETERS:
            setattr(self, spec.name, defaults[spec.name])
            self.register_variable(_RealVariable(spec.name, causality=Causality.parameter,
                                                 variability=Variability.fixed, initial=Initial.exact,
                                                 description=spec.description))
        for var in self.INPUTS:
            setattr(self, var.name, var.start)
            self.register_variable(_RealVariable(var.name, causality=Causality.input,
                                                 variability=Variability.continuous, description=var.description))
        for var in self.OUTPUTS:
            setattr(self, var.name, var.start)
            self.register_variable(_RealVariable(var.name, causality=Causality.output,
                                                 variability=Variability.continuous,
                                                 initial=Initial.calculated, description=var.description))

    def _fmi3_setup(self, from_host: bool) -> None:
        """FMI 3.0 only: the independent variable ``time`` (value reference 0, the FMU's clock), and the
        resources folder that pythonfmu3's library puts in front of ``sys.path`` at every instantiation
        taken out again (the bundle's modules are imported by then; left in, sys.path grew by one entry
        per instance).  ``from_host``: created by pythonfmu3's library (which passes a ``logger``), not by
        its builder, which removes its own entry itself."""
        import sys

        self.register_variable(_RealVariable(self.independent_name(), causality=Causality.independent,
                                             variability=Variability.continuous, description="simulation time",
                                             getter=lambda: self.fmu_time, setter=lambda value: None))
        if from_host and self.resources and sys.path and sys.path[0] == self.resources:
            del sys.path[0]

    @classmethod
    def independent_name(cls) -> str:
        """Name of the FMI 3.0 independent variable: ``time``, or ``t`` where the FMU already has a
        variable called ``time`` (SignalSource's step time, a name its FMI 2.0 interface keeps)."""
        taken = {v.name for v in (*cls.PARAMETERS, *cls.INPUTS, *cls.OUTPUTS)}
        return "t" if "time" in taken else "time"

    @classmethod
    def default_values(cls) -> dict[str, float]:
        """Start values of the parameters: the paper file's section ``DEFAULTS``."""
        return paper_values(*cls.DEFAULTS, cls.PARAMETERS) if cls.PARAMETERS else {}

    # --- metadata for build_fmus.py ---------------------------------------
    @classmethod
    def variable_table(cls) -> dict[str, dict[str, Any]]:
        """``{name: {unit, min, max, causality}}`` for post-processing modelDescription.xml."""
        table: dict[str, dict[str, Any]] = {}
        for spec in cls.PARAMETERS:
            lo = spec.minimum if (spec.minimum is not None and not spec.strict_min) else None
            table[spec.name] = dict(unit=spec.unit, min=lo, max=spec.maximum, causality="parameter")
        for var in cls.INPUTS:
            table[var.name] = dict(unit=var.unit, min=var.minimum, max=var.maximum, causality="input")
        for var in cls.OUTPUTS:
            table[var.name] = dict(unit=var.unit, min=var.minimum, max=var.maximum, causality="output")
        return table

    # --- hooks for the concrete adapters -----------------------------------
    def build(self, params: ParameterSet) -> None:
        """Create ``self.physics`` from validated parameters and set the initial outputs."""
        raise NotImplementedError

    def advance(self, t: float, h: float) -> None:
        """Move the physics from ``t`` to ``t + h`` with the current inputs and set the outputs."""
        raise NotImplementedError

    def numpy_in_step(self, t: float, h: float) -> bool:
        """Whether the step from ``t`` by ``h`` computes with numpy (``NUMPY_PHYSICS``; a sampled controller
        between its samples only holds its output): the step then runs under ``np.errstate``."""
        return True

    def internal_state(self) -> list:
        """Physics memory that is not a registered variable (JSON-serialisable)."""
        return []

    def restore_internal(self, state: list) -> None:
        pass

    def sampled_state(self) -> list:
        """Internal state of a sampled controller: its clock and its memory."""
        c, before = self.physics.clock, self.physics.before_first
        return [c.t0, c.k, self.physics.u, list(self.physics.state),
                None if before is None else [list(before[0]), before[1]]]

    def prime_sampled(self, mem, body: int) -> bool:
        """:meth:`native_prime` of a sampled controller (kernels.c: ``hs_native_sampled_hold``): its clock, once
        the first step has retaken the provisional sample of the initialisation."""
        from ..controllers import TIME_TOLERANCE

        if self.physics.before_first is not None:
            return False
        c = self.physics.clock
        mem[body:body + 4] = [c.t0, float(c.k), c.ts, TIME_TOLERANCE]
        return True

    def restore_sampled(self, state: list) -> None:
        t0, k, u, st, before = state
        c = self.physics.clock
        c.t0, c.k, self.physics.u, self.physics.state = t0, int(k), u, list(st)
        self.physics.before_first = None if before is None else (list(before[0]), before[1])

    # --- helpers -------------------------------------------------------------
    def parameter_set(self) -> ParameterSet:
        values = {spec.name: getattr(self, spec.name) for spec in self.PARAMETERS}
        return ParameterSet(self.PARAMETERS, values, owner=self.instance_name)

    def fail(self, message: str) -> None:
        """Log an error message for the host and raise (the FMI call then fails; while the outputs are
        computed provisionally in initialisation mode, only raise)."""
        if not self._quiet:
            self.log(message, Status.error)
        raise FMUInputError(message)

    def _values(self, variables: tuple[Var, ...], what: str) -> tuple:
        """The values of ``variables`` (this instance's inputs or outputs, ``what``) as a tuple."""
        key = (type(self), what)
        getter = _GETTERS.get(key)
        if getter is None:
            get = operator.attrgetter(*(v.name for v in variables))
            getter = _GETTERS[key] = get if len(variables) > 1 else (lambda slave: (get(slave),))
        return getter(self)

    def _check_finite(self, variables: tuple[Var, ...], what: str, values: tuple | None = None) -> None:
        """Fail (logged, naming the variable, value and unit) if one of ``variables`` is not finite;
        ``values``: theirs, if the caller has them already."""
        if not variables:
            return
        if values is None:
            values = self._values(variables, what)
        # the sum is finite when every term is (NaN and Inf propagate); an overflow of the sum alone
        # (terms near 1e308) goes on to the check of each term
        if math.isfinite(sum(values)):
            return
        for var in variables:
            value = getattr(self, var.name)
            if not math.isfinite(value):
                self.fail(f"{self.instance_name}: {what} {var.name} = {value} {var.unit} at t = {self.fmu_time:.9g} s "
                          f"is not finite")

    # --- FMI life cycle ------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time=None, tolerance=None):
        self.fmu_time = float(start_time)

    def _numerical_failure(self, exc: Exception) -> None:
        """An overflow, a runaway sub-step count or a singular matrix: an error the host is told about
        (with the values that caused it), never a warning on stderr or a hang."""
        self.fail(f"{self.instance_name}: numerical failure at t = {self.fmu_time:.9g} s: "
                  f"{type(exc).__name__}: {exc}")

    def _build_checked(self) -> None:
        """``build`` from the current parameters, validated, with numerical trouble raised as
        :class:`FMUInputError` (logged)."""
        try:
            with np.errstate(all="raise"), warnings.catch_warnings():
                warnings.simplefilter("error")
                self.build(self.parameter_set())
        except ParameterError as exc:
            self.fail(f"{self.instance_name}: {exc}")
        except (ArithmeticError, ValueError, np.linalg.LinAlgError, Warning) as exc:
            self._numerical_failure(exc)

    def enter_initialization_mode(self):
        self._in_init = True
        self._init_outputs_stale = True

    def _initial_outputs(self) -> None:
        """Initialisation mode: compute the outputs that ``exit_initialization_mode`` will give, from the
        parameters and inputs set so far, without reporting anything: a bad parameter or a non-finite
        value leaves the outputs at their start values, and the error is reported at exit as always."""
        self._init_outputs_stale = False
        names = [v.name for v in self.OUTPUTS]
        before = [getattr(self, n) for n in names]
        self._quiet = True                      # no error message before the exit
        try:
            self._build_checked()
            ok = all(math.isfinite(getattr(self, n)) for n in names)
        except FMUInputError:
            ok = False
        finally:
            self._quiet = False
        if not ok:
            for n, v in zip(names, before):
                setattr(self, n, v)
        self.physics = None              # provisional: exit_initialization_mode builds it afresh

    def exit_initialization_mode(self):
        provisional, self._in_init = self._in_init, False
        try:
            if provisional or self.physics is None:
                self._build_checked()
            # else: a state taken after an exit was restored in initialisation mode, and it stands
            self._check_finite(self.INPUTS, "input")
            self._check_finite(self.OUTPUTS, "output")
            if self._xblock is not None:
                self._x_write()
        except FMUInputError:
            if not self.guarded:
                raise
        finally:
            if self._nmem is not None:      # the first step is the adapter's own: it writes the native memory
                self._nmem[NM_READY] = 0.0

    def do_step(self, current_time: float, step_size: float) -> bool:
        block, mem = self._xblock, self._nmem
        if mem is not None:
            mem[NM_READY] = 0.0             # current again only if this step succeeds
        if block is not None and block[self._x_pending]:    # inputs the host set since the last step
            unpack, offset, names = self._x_in
            self.__dict__.update(zip(names, unpack(block, offset)))
            block[self._x_pending] = 0.0
        try:
            if not 0.0 < step_size < math.inf:
                self.fail(f"{self.instance_name}: communication step {step_size} s must be > 0")
            self.fmu_time = current_time
            if not self.guarded:     # the guard checks the inputs in C before it forwards a step
                self._check_finite(self.INPUTS, "input")
            try:
                if self.NUMPY_PHYSICS and self.numpy_in_step(current_time, step_size):
                    with np.errstate(all="raise"):
                        self.advance(current_time, step_size)
                else:
                    self.advance(current_time, step_size)
            except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
                self._numerical_failure(exc)
            self.fmu_time = current_time + step_size
            outputs = self._values(self.OUTPUTS, "output")
            if not math.isfinite(sum(outputs)):                 # one sum: finite when every output is
                self._check_finite(self.OUTPUTS, "output", outputs)
            if block is not None:                               # _x_write, inlined: the step's hot path
                pack, offset = self._x_out
                pack(block, offset, *outputs)
                block[self._x_fresh] = 1.0
                if mem is not None and self.native_prime(mem, self._nbody, step_size):
                    mem[NM_TIME] = self.fmu_time
                    mem[NM_READY] = 1.0
        except FMUInputError:
            if FMI_VERSION == 3:        # pythonfmu3 returns the step's status: fmi3Error, guarded or not
                return Fmi3StepResult(status=Status.error)
            if not self.guarded:
                raise
        return _STEP_OK

    # --- variable access (pythonfmu's generic versions check types per value) ------
    def _names(self) -> list[str]:
        names = self.__dict__.get("_vr_names")
        if names is None:
            known = _NAMES.get(type(self))
            if known is not None and known[0] is self.vars:     # the class's shared table (_VARIABLES)
                names = known[1]
            else:
                # FMI 3.0's independent variable reads the FMU's clock
                independent = getattr(Causality, "independent", None)
                names = ["fmu_time" if independent is not None and v.causality == independent else v.name
                         for v in self.vars.values()]
                _NAMES[type(self)] = (self.vars, names)
            self._vr_names = names
        return names

    # every variable is a plain instance attribute (set in __init__): read and written in the instance's
    # dict by C-level map/zip, no Python loop per value
    def get_real(self, vrs):
        if self._in_init and self._init_outputs_stale:
            self._initial_outputs()
        names = self._names()
        return [getattr(self, names[vr]) for vr in vrs]

    def set_real(self, vrs, values):
        if vrs and vrs[0] == LINK_VR:
            self._link(values)
            return
        names = self._names()
        for vr, value in zip(vrs, values):
            setattr(self, names[vr], value)
        self._init_outputs_stale = True

    # --- the guard's exchange block ----------------------------------------------------------------------
    def _link(self, values) -> None:
        """Take the guard's exchange block (components/native/guard_common.h, "the exchange block"): ``values``
        are its address and its number of value references.  In step mode the guard keeps there the inputs a
        host sets and answers a host's gets of inputs and outputs from it; this instance takes its inputs
        from the block at the start of a step (when the guard marked them pending) and writes its outputs
        into it at the end (and at the exit of initialisation).  Acknowledged by writing the length into the
        block's ``XW_ACK`` word; not taken (the guard then forwards every call) unless the inputs and the
        outputs each have consecutive value references, as the adapters register them."""
        self._xblock = None
        address, n = int(values[0]), int(values[1])
        if not self.guarded or address <= 0:
            return
        known = _LINKS.get(type(self))
        if known is None or known[0] is not self.vars or known[1] != n:
            known = _LINKS[type(self)] = (self.vars, n, self._link_layout(n))
        layout = known[2]
        if layout is None:
            return
        self._x_in, self._x_out, self._x_pending, self._x_fresh = layout
        block = (ctypes.c_double * (n + XW_WORDS)).from_address(address)
        # the direct step: the guard calls _direct_step(self, t, h) itself, not through pythonfmu's doStep. The
        # guard borrows both objects: the instance lives as long as pythonfmu keeps it (the guard links again
        # after every instantiation and reset and forgets them when pythonfmu releases it), and the instance
        # keeps the function it handed over (a module attribute rebound later cannot free it)
        self._direct_fn = _direct_step
        if max(id(_direct_step), id(self)) < 2 ** 53:          # exact in a double
            block[n + XW_STEP_FN] = float(id(self._direct_fn))
            block[n + XW_SELF] = float(id(self))
        self._native_link(block, n)
        block[n + XW_ACK] = float(n)
        self._xblock = block

    def _native_link(self, block, n: int) -> None:
        """Hand the guard this instance's native step (``NATIVE``, if the package's kernels have it and
        ``HYDROSERVO_NATIVE_STEP`` is not 0): its function, a new memory (gather and scatter maps by value
        reference, then the body) and :func:`_native_pull`.  The memory is not current (``NM_READY`` 0)
        until the adapter's own first step."""
        self._nmem = None
        if not self.NATIVE or os.environ.get("HYDROSERVO_NATIVE_STEP", "") == "0":
            return
        from .kernels import library

        lib = library()
        fn = getattr(lib, f"hs_native_{self.NATIVE}", None) if lib is not None else None
        if fn is None:
            return
        known = _NATIVE_MAPS.get(type(self))
        if known is None or known[0] is not self.vars or known[1] is not fn:
            # per class, once: the memory's first words (header, gather and scatter maps), its type, the
            # function's address and the outputs' unpacking (a link is made at every instantiation and reset)
            vr = {name: i for i, name in enumerate(self._names())}
            gather = [float(vr[name]) for name in self.NATIVE_GATHER]
            scatter = [float(vr[name]) for name in self.NATIVE_SCATTER]
            g0 = NM_HEADER
            s0 = g0 + len(gather)
            b0 = s0 + len(scatter)
            head = [0.0] * NM_HEADER + gather + scatter
            head[NM_GATHER], head[NM_SCATTER], head[NM_BODY] = float(g0), float(s0), float(b0)
            mem_type = ctypes.c_double * (b0 + self.NATIVE_BODY)
            template = bytes(mem_type(*head))
            names = tuple(v.name for v in self.OUTPUTS)
            out = (struct.Struct(f"={len(names)}d").unpack_from, self._x_out[1], names)
            known = _NATIVE_MAPS[type(self)] = (self.vars, fn, ctypes.cast(fn, ctypes.c_void_p).value or 0,
                                                mem_type, template, b0, out)
        _, _, fn_address, mem_type, template, b0, out = known
        mem = mem_type.from_buffer_copy(template)
        addresses = (fn_address, ctypes.addressof(mem), id(_native_pull))
        if max(addresses) >= 2 ** 53:                                  # not exact in a double
            return
        self._x_out_names = out
        self._nmem, self._nbody = mem, b0
        self._native_pull_fn = _native_pull     # kept by the instance, as the direct step's function
        block[n + XW_NATIVE_FN], block[n + XW_NATIVE_MEM], block[n + XW_PULL_FN] = (float(a) for a in addresses)

    def native_prime(self, mem, body: int, h: float) -> bool:
        """After the adapter's own step of ``h``: write the native step's constants and state into ``mem``
        from ``body`` on; True if the native step can take the next step from them."""
        return False

    def native_take(self, mem, body: int) -> None:
        """After native steps: take the state they left in ``mem`` (from ``body`` on) into the adapter."""

    def _link_layout(self, n: int):
        """Where the inputs and outputs lie in an exchange block of ``n`` values, or None if they do not lie
        as the adapters register them (inputs, then outputs, each at consecutive value references)."""
        variables = list(self.vars.items())
        if n != len(variables) or [vr for vr, _ in variables] != list(range(n)):
            return None
        names = self._names()
        ins = [vr for vr, v in variables if v.causality == Causality.input]
        outs = [vr for vr, v in variables if v.causality == Causality.output]
        if not outs or any(b - a != 1 for seq in (ins, outs) for a, b in zip(seq, seq[1:])):
            return None
        if tuple(names[vr] for vr in outs) != tuple(v.name for v in self.OUTPUTS):
            return None                                 # outputs in another order than OUTPUTS
        x_in = (struct.Struct(f"={len(ins)}d").unpack_from, 8 * (ins[0] if ins else 0), tuple(names[vr] for vr in ins))
        x_out = (struct.Struct(f"={len(outs)}d").pack_into, 8 * outs[0])
        return x_in, x_out, n + XW_PENDING, n + XW_FRESH

    def _x_write(self, outputs: tuple | None = None) -> None:
        """The outputs (``OUTPUTS`` order; read here if not given) into the exchange block, marked fresh."""
        pack, offset = self._x_out
        pack(self._xblock, offset, *(outputs if outputs is not None else self._values(self.OUTPUTS, "output")))
        self._xblock[self._x_fresh] = 1.0

    # FMI 3.0 names of the same calls (pythonfmu3 calls these)
    get_float64 = get_real
    set_float64 = set_real

    # --- FMU state -------------------------------------------------------------
    def _get_fmu_state(self) -> dict[str, Any]:
        state = {var.name: getattr(self, name) for var, name in zip(self.vars.values(), self._names())}
        state["__time__"] = self.fmu_time
        # before exitInitializationMode there is no physics state yet (None): the parameters and inputs
        # of the state are what the exit builds it from
        state["__internal__"] = None if (self.physics is None or self._in_init) else self.internal_state()
        return state

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        """Restore a state from :meth:`_get_fmu_state`: its variables, then the physics object rebuilt from
        its parameter values (the instance may have been initialised with others, or reset since), then
        the physics memory.  A state of another FMU (or another build with other variables) is refused with
        an error message, not half-applied (and never an exception through pythonfmu, which would make the
        call fatal)."""
        if self._nmem is not None:          # the next step is the adapter's own: it writes the native memory
            self._nmem[NM_READY] = 0.0
        try:
            by_name = {v.name: v for v in self.vars.values()}
            if not isinstance(state, dict) or not set(by_name) <= set(state) or "__internal__" not in state:
                self.fail(f"{self.instance_name}: the FMU state to restore is not a state of this "
                          f"{type(self).__name__} FMU")
            independent = getattr(Causality, "independent", None)
            for var, attr in zip(self.vars.values(), self._names()):
                # the independent variable (FMI 3.0) is the clock, restored from __time__ below
                if var.setter is not None and (independent is None or var.causality != independent):
                    setattr(self, attr, state[var.name])
            self.fmu_time = state.get("__time__", self.fmu_time)
            internal = state["__internal__"]
            self._init_outputs_stale = True
            if self.PHYSICS is None:
                return
            if internal is None:           # a state from before exitInitializationMode
                if self.physics is not None and not self._in_init:
                    self._build_checked()      # into a running instance: as its exit would have left it
                else:
                    self.physics = None
                return
            try:
                params = self.parameter_set()
                with np.errstate(all="raise"), warnings.catch_warnings():
                    warnings.simplefilter("error")
                    self.physics = self.PHYSICS(params)
            except (ParameterError, ArithmeticError, ValueError, np.linalg.LinAlgError, Warning) as exc:
                self.physics = None
                self.fail(f"{self.instance_name}: the FMU state to restore has parameters this "
                          f"{type(self).__name__} FMU refuses: {exc}")
            try:
                self.restore_internal(internal)
            except (TypeError, ValueError, IndexError, KeyError) as exc:
                self.physics = None
                self.fail(f"{self.instance_name}: the FMU state to restore does not fit this "
                          f"{type(self).__name__} FMU ({type(exc).__name__}: {exc})")
            self._in_init = False          # the physics is the state's, no longer provisional
        except FMUInputError:
            if not self.guarded:
                raise
