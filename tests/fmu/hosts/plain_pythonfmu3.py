"""Host script of fmi3_test.py (run in a fresh process by the test that names it)."""
import math, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi3 import FMU3Slave
path = sys.argv[1]
md = read_model_description(path)
s = FMU3Slave(guid=md.guid, unzipDirectory=fmpy.extract(path), modelIdentifier="Plain", instanceName="p")
s.instantiate(logMessage=lambda *a: None); s.enterInitializationMode(); s.exitInitializationMode()
s.setFloat64([1], [math.nan])
for _ in range(2):
    try:
        s.doStep(0.0, 0.1)
    except Exception:
        pass
s.freeInstance()
sys.exit(3)
