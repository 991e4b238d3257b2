"""pythonfmu adapters: one module per FMU, each a thin layer over :mod:`components`.

pythonfmu finds the FMU class in the script with the regular expression
``class X(Fmi2Slave):``, so each adapter imports the project's base class under
the name ``Fmi2Slave``.  The same adapters make the FMI 3.0 editions (build_fmus.py
``--fmi 3``): the base class then derives from pythonfmu3's ``Fmi3Slave``.
"""

#: FMU name -> adapter module (file components/adapters/<name>.py)
FMU_NAMES = (
    "ProportionalValve",
    "Cylinder",
    "TranslationalLoad",
    "Servovalve",
    "GearMotor",
    "RotationalLoad",
    "PIDController",
    "StateFeedbackController",
    "SignalSource",
)
