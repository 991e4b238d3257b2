"""Scenario runner: FMPy co-simulation of the HydroServo FMUs.

* :func:`run` -- run a scenario by name with overrides, get a result with named signals;
* :mod:`scenarios.master` -- the co-simulation master (FMI 2.0 and 3.0 FMUs);
* :mod:`scenarios.instances` -- FMPy's ``FMU2Slave``/``FMU3Slave`` behind one interface, and the instance pool;
* :mod:`scenarios.catalogue` -- experiment files and ``--set`` overrides;
* :mod:`scenarios.ssp` -- SystemStructure.ssd reading/writing;
* :mod:`scenarios.reference` -- monolithic ``solve_ivp`` references;
* :mod:`scenarios.tools.bench` -- co-simulation cost against a monolithic RK4 baseline.
"""
import signal as _signal
import sys as _sys

_argv = getattr(_sys, "orig_argv", [])
if "-m" in _argv[:-1] and _argv[_argv.index("-m") + 1] == "scenarios" and _sys.argv[:1] == ["-m"]:
    # ``python -m scenarios``: SIGINT blocked while numpy and the runner load, until the command line's main()
    # (scenarios/tools/cli.py) takes it.  A Ctrl-C meanwhile then ends as one line, and every thread a library
    # starts here (BLAS) inherits the block, so SIGINT only ever reaches the main thread -- which the sweep
    # needs to start its local workers with SIGINT ignored (scenarios/tools/sweep_cluster.make_client)
    _signal.pthread_sigmask(_signal.SIG_BLOCK, {_signal.SIGINT})

from .model import ScenarioError  # noqa: E402
from .run import run  # noqa: E402

__all__ = ["run", "ScenarioError"]
