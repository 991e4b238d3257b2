"""Physics core of the HydroServo FMUs: one module per subsystem, SI units, no FMI imports.

* :mod:`components.pressure_valve` -- proportional pressure control valve (Cho 2001)
* :mod:`components.cylinder` -- double-acting cylinder (Cho 2001)
* :mod:`components.servovalve` -- servovalve (Kim & Chang 1992)
* :mod:`components.gear_motor` -- gear motor with nonlinear losses (Kim & Chang 1992)
* :mod:`components.loads` -- translational and rotational loads
* :mod:`components.controllers` -- sampled-controller base and PID
* :mod:`components.interfaces` -- connectors, sign conventions, coupling
* :mod:`components.parameters` -- parameter specs and the per-paper parameter files
* :mod:`components.adapters` -- the thin pythonfmu adapters (one FMU each)
"""
