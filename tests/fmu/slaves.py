"""FMPy slaves of either edition for the FMU tests: open one, initialise it, and the state calls by name.

FMPy spells the same FMI calls differently per edition (``getReal``/``getFloat64``,
``getFMUstate``/``getFMUState`` ...); the tests that run on both editions use :func:`calls`.
"""
from __future__ import annotations

from types import SimpleNamespace

import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave


def open_slave(folder, name, instance="a"):
    """FMPy's slave of ``folder/name.fmu`` (FMI 2.0 or 3.0, from its modelDescription) and its
    ``{variable: value reference}``."""
    path = str(folder / f"{name}.fmu")
    md = read_model_description(path)
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
            instanceName=instance)
    return s, {v.name: v.valueReference for v in md.modelVariables}


def instantiate(s, messages=None):
    """Instantiate with logging on; the FMU's log messages go to ``messages`` as (status, text) when given."""
    if isinstance(s, FMU3Slave):
        log = None if messages is None else (lambda env, status, cat, msg: messages.append((status, msg.decode())))
        s.instantiate(loggingOn=True, logMessage=log)
        return
    from fmpy.fmi2 import defaultCallbacks, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE

    cb = fmi2CallbackFunctions()
    cb.logger = (defaultCallbacks.logger if messages is None else
                 fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: messages.append((status, msg.decode()))))
    cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
    s._test_callbacks = cb                      # kept alive as long as the slave
    s.instantiate(callbacks=cb, loggingOn=True)


def enter_initialization(s):
    if isinstance(s, FMU3Slave):
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0)
        s.enterInitializationMode()


def initialise(s, vr, params=None, inputs=None, messages=None):
    """Instantiate and initialise at t = 0 with ``params`` and ``inputs`` set (see :func:`instantiate`)."""
    instantiate(s, messages)
    enter_initialization(s)
    set_ = calls(s).set
    for k, v in {**(params or {}), **(inputs or {})}.items():
        set_([vr[k]], [v])
    s.exitInitializationMode()


def calls(s) -> SimpleNamespace:
    """The value and state calls of ``s`` under one set of names."""
    if isinstance(s, FMU3Slave):
        return SimpleNamespace(get=s.getFloat64, set=s.setFloat64, get_state=s.getFMUState, set_state=s.setFMUState,
                               free_state=s.freeFMUState, serialize=s.serializeFMUState,
                               deserialize=s.deserializeFMUState)
    return SimpleNamespace(get=s.getReal, set=s.setReal, get_state=s.getFMUstate, set_state=s.setFMUstate,
                           free_state=s.freeFMUstate, serialize=s.serializeFMUstate,
                           deserialize=s.deSerializeFMUstate)
