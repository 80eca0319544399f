"""A pythonfmu slave with Modelica-style names, for the tests: the hand force of a
human passes through an assistance gain on its way to the arm.

    hand.y[i] = assist.k * hand.u[i]   if assist.on, else hand.u[i]    (i = 1, 2)

Its variables are named as a Modelica tool names them: dotted records (``assist.k``)
and indexed elements (``hand.u[1]``). pythonfmu (the exporter, from PyPI) writes the
model description; this project's generator plays no part. Built by ``make testfmus``
into build/testfmus/assist_gain.fmu."""
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class Assist:
    """The record behind ``assist.*``: pythonfmu reaches a dotted name through
    attributes (``assist.k`` is ``self.assist.k``)."""

    def __init__(self):
        self.k = 1.0
        self.on = True


class assist_gain(Fmi2Slave):  # pythonfmu names the FMU after the class
    author = "exo-cosim tests"
    description = "hand force through an assistance gain (Modelica-style names)"

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.assist = Assist()
        self.u = [0.0, 0.0]
        self.y = [0.0, 0.0]
        self.register_variable(Real("assist.k", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable, description="assistance gain"))
        self.register_variable(Boolean("assist.on", causality=Fmi2Causality.parameter,
                                       variability=Fmi2Variability.tunable, description="apply the gain"))
        for i in range(2):
            self.register_variable(Real(f"hand.u[{i + 1}]", causality=Fmi2Causality.input,
                                        getter=self._getter(self.u, i), setter=self._setter(self.u, i)))
        for i in range(2):
            self.register_variable(Real(f"hand.y[{i + 1}]", causality=Fmi2Causality.output,
                                        getter=self._getter(self.y, i)))

    @staticmethod
    def _getter(values, i):
        return lambda: values[i]

    @staticmethod
    def _setter(values, i):
        def set_value(v):
            values[i] = v
        return set_value

    def _update(self):
        gain = self.assist.k if self.assist.on else 1.0
        self.y[:] = [gain * u for u in self.u]

    def exit_initialization_mode(self):
        self._update()

    def do_step(self, current_time, step_size):
        self._update()
        return True
