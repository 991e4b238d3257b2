"""Host script of host_patterns_test.py (run in a fresh process by the test that names it)."""
import sys, fmpy, numpy as np
first, second, import_first = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
if import_first:
    import components.servovalve                      # the host holds the project's own package
for path in (first, second, first):
    r = fmpy.simulate_fmu(path, stop_time=0.3, step_size=1e-3, output_interval=0.1,
                          start_values={"u": 2.0, "p_A": 4e6, "p_B": 3e6})
    print(path, float(r["x_v"][-1]))
