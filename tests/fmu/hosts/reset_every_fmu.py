"""Host script of host_patterns_test.py (run in a fresh process by the test that names it)."""
import json, sys, fmpy
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
d, inputs, source = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
def trajectory(s, vr, start, outs):
    fmi3 = isinstance(s, FMU3Slave)
    get, set_ = (s.getFloat64, s.setFloat64) if fmi3 else (s.getReal, s.setReal)
    if fmi3:
        s.enterInitializationMode(startTime=0.0)
    else:
        s.setupExperiment(startTime=0.0); s.enterInitializationMode()
    for k, v in start.items():
        set_([vr[k]], [v])
    s.exitInitializationMode()
    rows = [get(outs)]
    for n in range(25):
        s.doStep(n * 1e-3, 1e-3)
        rows.append(get(outs))
    for k, v in start.items():          # then drive it elsewhere: a reset must forget all of this
        if k in inputs_of:              # (fixed parameters may not be set after initialisation)
            set_([vr[k]], [1.5 * v])
    for n in range(25, 40):
        s.doStep(n * 1e-3, 1e-3)
    s.terminate()
    return rows
report = {}
for name, start in inputs.items():
    start = dict(start) if name != "SignalSource" else dict(source)
    path = f"{d}/{name}.fmu"
    md = read_model_description(path)
    unzip = fmpy.extract(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    inputs_of = {v.name for v in md.modelVariables if v.causality == "input"}
    outs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
    def slave(inst):
        cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
        s = cls(guid=md.guid, unzipDirectory=unzip, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName=inst)
        s.instantiate()
        return s
    a = slave("used")
    first = trajectory(a, vr, start, outs)
    a.reset()                           # controller memory and internal integrators included
    again = trajectory(a, vr, start, outs)
    fresh = trajectory(slave("fresh"), vr, start, outs)
    report[name] = dict(reset_equals_fresh=again == fresh, first_equals_fresh=first == fresh,
                        moved=first[-1] != [0.0] * len(outs))
print(json.dumps(report))
