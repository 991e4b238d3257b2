"""Host script of fmi3_test.py (run in a fresh process by the test that names it)."""
import json, resource, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi3 import FMU3Slave
d, cycles = sys.argv[1], int(sys.argv[2])
def slave(name, inst, unzip=None):
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    s = FMU3Slave(guid=md.guid, unzipDirectory=unzip or fmpy.extract(path),
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=inst)
    return s, {v.name: v.valueReference for v in md.modelVariables}, md
report = {}
# instantiate/free cycles: peak RSS and sys.path
unzip = fmpy.extract(f"{d}/Servovalve.fmu")
s, vr, md = slave("Servovalve", "cycled", unzip)
def cycle():
    s.instantiate(); s.enterInitializationMode(startTime=0.0); s.exitInitializationMode(); s.terminate()
    s.fmi3FreeInstance(s.component)
for _ in range(200):
    cycle()
r0, p0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, len(sys.path)
for _ in range(cycles):
    cycle()
report["cycles"] = dict(rss_kb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0, path_growth=len(sys.path) - p0)
# a failed instance among healthy ones, then exit
bad, vrb, _ = slave("ProportionalValve", "bad")
bad.instantiate(logMessage=lambda *a: None); bad.enterInitializationMode(startTime=0.0)
bad.setFloat64([vrb["spool_mass"]], [0.0])
try:
    bad.exitInitializationMode()
except FMICallException as exc:
    report["failed_status"] = exc.status
bad.freeInstance()
print(json.dumps(report))
sys.exit(3)
