"""Host script of host_patterns_test.py (run in a fresh process by the test that names it)."""
import resource, sys, json
import fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
d, names, n = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
growth = {}
for name in names:
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    unzip = fmpy.extract(path)
    for i in range(n):
        s = FMU2Slave(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName=name)
        s.instantiate(); s.setupExperiment(startTime=0); s.enterInitializationMode(); s.exitInitializationMode()
        s.terminate(); s.freeInstance()
        if i == 99:
            r0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    growth[name] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - r0   # kB on Linux
print(json.dumps(growth))
