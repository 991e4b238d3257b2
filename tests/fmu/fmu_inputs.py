"""Inputs shared by the FMU tests."""

#: inputs that make every FMU do something (its outputs move away from their start values)
INPUTS = {
    "ProportionalValve": {"v_i": 3.0, "p_A": 3.9e6, "p_B": 3.1e6},
    "Cylinder": {"Q_A": 1e-5, "Q_B": -1e-5, "dQA_dpA": -1e-10, "dQB_dpB": -1e-10, "p_A_lin": 3.5e6,
                 "p_B_lin": 3.5e6, "k_load": 6.45e6},
    "TranslationalLoad": {"y": 1e-4},
    "Servovalve": {"u": 2.0, "p_A": 4e6, "p_B": 3e6},
    "GearMotor": {"Q_A": 1e-4, "Q_B": -1e-4},
    "RotationalLoad": {"omega": 10.0},
    "PIDController": {"r": 1.0, "y": 0.2},
    "StateFeedbackController": {"r": 50.0, "y": 3.0},
    "SignalSource": {},
}
