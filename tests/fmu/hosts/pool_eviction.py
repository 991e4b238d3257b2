"""Host script of host_patterns_test.py (run in a fresh process by the test that names it)."""
import os, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
path, fmi = sys.argv[1], sys.argv[2]
md = read_model_description(path)
unzip = fmpy.extract(path)
vr = {v.name: v.valueReference for v in md.modelVariables}
def run(name):
    cls = FMU3Slave if fmi == "3" else FMU2Slave
    s = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    s.instantiate()
    if fmi == "3":
        s.enterInitializationMode(startTime=0.0); s.setFloat64([vr["u"]], [2.0]); s.exitInitializationMode()
        s.doStep(0.0, 1e-3); x = s.getFloat64([vr["x_v"]])[0]
    else:
        s.setupExperiment(startTime=0.0); s.enterInitializationMode(); s.setReal([vr["u"]], [2.0])
        s.exitInitializationMode(); s.doStep(0.0, 1e-3); x = s.getReal([vr["x_v"]])[0]
    s.terminate(); s.freeInstance()
    return x
xs = [run(n) for n in "abcdefg"] + [run(n) for n in "gfedcba"]     # 7 names through a pool of 2
assert len(set(xs)) == 1, xs
print("ok", xs[0])
sys.exit(3)
