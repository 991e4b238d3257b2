"""Host script of fmus_test.py (run in a fresh process by the test that names it)."""
import sys, fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi1 import FMICallException
def mk(path, name):
    md = read_model_description(path)
    return FMU2Slave(guid=md.guid, unzipDirectory=fmpy.extract(path),
                     modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name), md
d = sys.argv[1]
v, md = mk(d + "/ProportionalValve.fmu", "valve")
others = [mk(d + "/Cylinder.fmu", "cyl")[0], mk(d + "/TranslationalLoad.fmu", "load")[0]]
for s in [v] + others:
    s.instantiate(); s.setupExperiment(startTime=0); s.enterInitializationMode()
v.setReal([next(x.valueReference for x in md.modelVariables if x.name == "spool_mass")], [0.0])
try:
    v.exitInitializationMode()
except FMICallException:
    pass
for s in others:
    s.freeInstance()   # in initialisation mode: fmi2Terminate is not allowed there, fmi2FreeInstance is
v.freeInstance()
sys.exit(3)
