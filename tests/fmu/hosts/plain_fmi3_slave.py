"""A plain pythonfmu3 FMU (no guard) whose do_step raises: built by fmi3_test.py's canary."""
import math
from pythonfmu3 import Fmi3Slave, Fmi3Causality, Fmi3Variability, Float64, Fmi3Initial

class Plain(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.time, self.u, self.y = 0.0, 0.0, 0.0
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))
        self.register_variable(Float64("u", causality=Fmi3Causality.input, variability=Fmi3Variability.continuous))
        self.register_variable(Float64("y", causality=Fmi3Causality.output, variability=Fmi3Variability.continuous,
                                       initial=Fmi3Initial.calculated))

    def do_step(self, t, h):
        if not math.isfinite(self.u):
            raise ValueError("u is not finite")
        self.y = 2.0 * self.u
        return True
