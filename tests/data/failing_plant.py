"""A test-only plant FMU that fills the plant role and raises at t = 0.5 s.

It holds the EE still and echoes the winch angles; it exists to show how the master reports
an FMU that fails part-way through a run.
"""
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class FailingPlant(Fmi2Slave):

    description = "plant stand-in that fails at t = 0.5 s (test fixture)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.values = {}
        for group, causality, start in (("zeta", "input", 0.0), ("q", "output", 0.0),
                                        ("qd", "output", 0.0), ("x", "output", 0.0),
                                        ("q_init", "parameter", 0.0), ("l0", "parameter", 4.0)):
            for i in (1, 2, 3):
                name = f"{group}[{i}]"
                self.values[name] = start
                variability = Fmi2Variability.fixed if causality == "parameter" else Fmi2Variability.continuous
                self.register_variable(Real(
                    name, causality=getattr(Fmi2Causality, causality), variability=variability,
                    description=f"{group} {i}",
                    getter=lambda n=name: self.values[n],
                    setter=lambda v, n=name: self.values.__setitem__(n, v)))

    def exit_initialization_mode(self):
        for i in (1, 2, 3):
            self.values[f"q[{i}]"] = self.values[f"q_init[{i}]"]
        self.values["x[1]"], self.values["x[2]"], self.values["x[3]"] = 1.0, -1.0, 0.25

    def do_step(self, current_time, step_size):
        if current_time >= 0.5 - 1e-12:
            raise RuntimeError(f"deliberate failure at t = {current_time}")
        return True
