"""Host pattern: ``fmpy.simulate_fmu(file)`` again and again, as a user's loop does (FMPy extracts the FMU
into a new folder at every call and deletes it after).  Prints JSON: peak-RSS growth per load after a
warm-up, and how many copies of the guard and of pythonfmu's library are mapped at the end.

    python reload_memory.py FMU LOADS
"""
import gc
import json
import resource
import sys

import fmpy


def mapped(fragment: str) -> int:
    """How many different files whose path contains ``fragment`` are mapped (deleted ones included)."""
    with open("/proc/self/maps") as fh:
        return len({line.split(maxsplit=5)[5].strip() for line in fh if len(line.split()) > 5 and fragment in line})


def main() -> None:
    fmu, loads = sys.argv[1], int(sys.argv[2])
    warm = 5
    for _ in range(warm):
        fmpy.simulate_fmu(fmu, stop_time=0.01, output_interval=1e-3)
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    for _ in range(loads):
        fmpy.simulate_fmu(fmu, stop_time=0.01, output_interval=1e-3)
        gc.collect()   # FMPy's own objects form cycles: collected here, they are not counted against the FMU
    after = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps(dict(kb_per_load=(after - before) / loads, loads=loads,
                          pythonfmu_copies=mapped("pythonfmu"),
                          guard_copies=mapped("/binaries/") - mapped("pythonfmu"))))


if __name__ == "__main__":
    main()
