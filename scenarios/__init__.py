"""Scenario runner: FMPy co-simulation of the HydroServo FMUs.

* :func:`run` -- run a scenario by name with overrides, get a result with named signals;
* :mod:`scenarios.master` -- the co-simulation master (FMI 2.0 and 3.0 FMUs);
* :mod:`scenarios.instances` -- FMPy's ``FMU2Slave``/``FMU3Slave`` behind one interface, and the instance pool;
* :mod:`scenarios.catalogue` -- experiment files and ``--set`` overrides;
* :mod:`scenarios.ssp` -- SystemStructure.ssd reading/writing;
* :mod:`scenarios.reference` -- monolithic ``solve_ivp`` references;
* :mod:`scenarios.tools.bench` -- co-simulation cost against a monolithic RK4 baseline.
"""
from .model import ScenarioError
from .run import run

__all__ = ["run", "ScenarioError"]
