"""Host script of host_patterns_test.py (run in a fresh process by the test that names it)."""
import json, sys, fmpy, numpy as np
d, inputs, source = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
def sim(name):
    start = dict(inputs[name]) if name != "SignalSource" else dict(source)
    r = fmpy.simulate_fmu(f"{d}/{name}.fmu", stop_time=0.02, step_size=1e-3, start_values=start)
    return r
first, report = {}, {}
for name in inputs:                      # three times in a row on each FMU
    runs = [sim(name) for _ in range(3)]
    first[name] = runs[0]
    report[name] = dict(same=all(np.array_equal(r, runs[0]) for r in runs),
                        moved=bool(any(np.any(runs[0][n] != 0) for n in runs[0].dtype.names[1:])))
for name in inputs:                      # then all nine in turn
    report[name]["same_in_turn"] = bool(np.array_equal(sim(name), first[name]))
print(json.dumps(report))
