"""Which instance of a paper-B scenario plays which part, found from the scenario itself:
the instance names are the scenario file's choice, and everything paper B's experiment
reads or sets (the subject's tables, the metrics' signals, the figures' series, the run
matrix's changes) is written against these roles instead.

- ``plant``: the one ``exo_dual`` instance;
- ``human_left`` / ``human_right``: the ``human_hand`` instances wired into the plant's
  left and right hand (exo_dual's ``u`` stacks the two arms, left then right: ``u[1]``
  and ``u[4]`` are each hand's first component);
- ``estimator``, ``ctrl``: the one ``intention_estimator`` and ``blf_dual`` instance, if
  the scenario has one (the plant check has neither).

A signal is written ``role.port`` (``"plant.lambda_n"``, ``"human_left.F_d[1]"``) and
``Roles.resolve`` turns it into the scenario's ``instance.port``."""
from __future__ import annotations

from dataclasses import dataclass

from ...cosim import Scenario, ScenarioError, Trace, split_port_ref

PLANT_FMU, HUMAN_FMU, ESTIMATOR_FMU, CONTROLLER_FMU = "exo_dual", "human_hand", "intention_estimator", "blf_dual"
HAND_INPUTS = {"human_left": "u[1]", "human_right": "u[4]"}  # exo_dual's u: left arm's hand 1..3, right 4..6


@dataclass(frozen=True)
class Roles:
    plant: str
    human_left: str
    human_right: str
    estimator: str | None
    ctrl: str | None

    @classmethod
    def of(cls, scenario: Scenario) -> "Roles":
        def only(fmu: str, required: bool) -> str | None:
            names = [n for n, inst in scenario.instances.items() if inst.fmu.stem == fmu]
            if len(names) > 1 or (required and not names):
                raise ScenarioError(scenario.source, "instances", f"paper B needs one {fmu} instance, found {names}")
            return names[0] if names else None

        plant = only(PLANT_FMU, required=True)
        humans = {}
        for role, port in HAND_INPUTS.items():
            wired = [a.instance for a, b in scenario.connections if b.instance == plant and b.port == port
                     and scenario.instances[a.instance].fmu.stem == HUMAN_FMU]
            if len(wired) != 1:
                raise ScenarioError(scenario.source, "wiring.connections",
                                    f"paper B needs one {HUMAN_FMU} instance driving {plant}.{port} ({role}), "
                                    f"found {wired}")
            humans[role] = wired[0]
        return cls(plant, humans["human_left"], humans["human_right"],
                   only(ESTIMATOR_FMU, required=False), only(CONTROLLER_FMU, required=False))

    def instance(self, role: str) -> str:
        name = getattr(self, role) if role in self.__dataclass_fields__ else None
        if name is None:
            raise KeyError(f"paper B's scenario has no {role!r} instance")
        return name

    def resolve(self, signal: str) -> str:
        """``role.port`` -> the scenario's ``instance.port``."""
        role, port = split_port_ref(signal)
        return f"{self.instance(role)}.{port}"


class RoleTrace:
    """A trace read by role (``trace["plant.q"]``), as paper B's metrics are written."""

    def __init__(self, trace: Trace, roles: Roles):
        self._trace, self._roles = trace, roles

    @property
    def time(self):
        return self._trace.time

    def __getitem__(self, signal: str):
        return self._trace[self._roles.resolve(signal)]
