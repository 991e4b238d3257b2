"""Host script of fmi3_test.py (run in a fresh process by the test that names it)."""
import json, math, sys, fmpy
from ctypes import byref
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave, fmi3Float32, fmi3ValueReference
d = sys.argv[1]
def slave(name, inst):
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier=md.coSimulation.modelIdentifier,
                  instanceName=inst)
    s.instantiate(logMessage=lambda *a: None)
    return s, {v.name: v.valueReference for v in md.modelVariables}
def status(call):
    try:
        call()
        return 0
    except FMICallException as exc:
        return exc.status
report = {}
# a function pythonfmu3 does not implement: fmi3Error, and the instance goes on
s, vr = slave("Servovalve", "a")
s.enterInitializationMode(startTime=0.0); s.exitInitializationMode()
report["float32_empty"] = status(lambda: s.fmi3GetFloat32(s.component, (fmi3ValueReference * 0)(), 0, (fmi3Float32 * 0)(), 0))
report["float32"] = status(lambda: s.fmi3GetFloat32(s.component, (fmi3ValueReference * 1)(1), 1, (fmi3Float32 * 1)(), 1))
s.setFloat64([vr["u"]], [1.0]); s.doStep(0.0, 1e-3)
report["after_float32_x_v"] = s.getFloat64([vr["x_v"]])[0]
# a state freed twice
state = s.getFMUState()
s.freeFMUState(state); s.freeFMUState(state)
report["freed_twice"] = True
s.terminate(); s.freeInstance()
# debug-logging categories do not hide an adapter's error from the guard
v, vrv = slave("ProportionalValve", "b")
v.setDebugLogging(True, ["logStatusWarning"])
v.enterInitializationMode(startTime=0.0)
v.setFloat64([vrv["spool_mass"]], [0.0])
report["categories_exit"] = status(v.exitInitializationMode)
v.freeInstance()
# a fatal error during recovery sticks: a failed cylinder given a gear motor's state
c, vrc = slave("Cylinder", "c")
c.enterInitializationMode(startTime=0.0); c.exitInitializationMode()
m, _ = slave("GearMotor", "m")
m.enterInitializationMode(startTime=0.0); m.exitInitializationMode()
foreign = m.getFMUState()
c.setFloat64([vrc["Q_A"]], [math.nan])
report["nan_step"] = status(lambda: c.doStep(0.0, 1e-4))
report["foreign_state"] = status(lambda: c.setFMUState(foreign))
report["reset_after"] = status(c.reset)
c.enterInitializationMode(startTime=0.0); c.exitInitializationMode(); c.doStep(0.0, 1e-4)
c.terminate(); c.freeInstance()
m.freeFMUState(foreign); m.terminate(); m.freeInstance()
print(json.dumps(report))
sys.exit(3)
