"""Regimes: the choices the papers leave open, as a set that applies to every
experiment. ``nominal`` is the scenario files as they are. ``paper`` (the file
``paper_regime.toml`` in the scenario folder, written by
``tools/calibrate_paper_regime.py``) is paper A's own regime, with errors of centimetres
so that the region mechanism is exercised, calibrated on EX1 alone.

A regime file::

    [regime]         name, description
    target_seeds     "shared" (the scenario's seed for every group) or "per_group"
                     (seed = seed_base + group), seed_base
    theta0           "model" (the controller's adaptive estimate starts at its model's
                     parameters, the FMU default) or "zero" (paper A: theta^(0) = 0)
    [fmu_parameters.FMU]  parameters for every instance of that FMU
    [calibration]    what the calibration tool varies and what it found (read by the tool)

A variant may flip the seeds or theta0 and scale the regime's parameters (e.g. the
target's frequencies); it applies to the calibration run of roles = "auto" as well.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass, field
from pathlib import Path

from ..cosim import CosimError, Scenario, Table, load_toml, scenario_dir, start_values

SEEDINGS, THETA0 = ("shared", "per_group"), ("model", "zero")
PAPER_REGIME_FILE = "paper_regime.toml"


@dataclass(frozen=True)
class Regime:
    name: str
    description: str = ""
    target_seeds: str = "shared"
    seed_base: int = 100
    theta0: str = "model"
    fmu_parameters: dict = field(default_factory=dict)
    calibration: dict = field(default_factory=dict)
    source: Path | None = None

    @classmethod
    def load(cls, path: Path) -> "Regime":
        raw = load_toml(path, "a regime file")
        top = Table(raw, path)
        top.only("regime", "fmu_parameters", "calibration")
        head = top.table("regime", required=True)
        head.only("name", "description", "target_seeds", "seed_base", "theta0")
        params = top.table("fmu_parameters")
        for fmu in params.keys():
            params.table(fmu)
        return cls(head.string("name", nonempty=True), head.string("description", default=""),
                   head.string("target_seeds", default="shared", choices=SEEDINGS),
                   head.integer("seed_base", default=100, lo=0, hi=2**31 - 1000),
                   head.string("theta0", default="model", choices=THETA0),
                   copy.deepcopy(params.value), copy.deepcopy(top.table("calibration").value), path)

    def parameters(self, scenario: Scenario, variant) -> dict[str, dict]:
        """FMU name -> parameters this regime (under `variant`) sets for `scenario`."""
        from .experiment import tables_of
        subjects = tables_of(scenario).subjects
        group = subjects.group if subjects else 1
        params = copy.deepcopy(self.fmu_parameters)
        per_group = (self.target_seeds == "per_group") != bool(variant and variant.flip_target_seeds)
        if per_group:
            params.setdefault("target", {})["seed"] = self.seed_base + group
        zero = (self.theta0 == "zero") != bool(variant and variant.flip_theta0)
        fmus = {inst.fmu.stem: inst.fmu for inst in scenario.instances.values()}
        if zero and "blf_controller" in fmus:
            size = len(start_values(fmus["blf_controller"], "theta0"))
            params.setdefault("blf_controller", {})["theta0"] = [0.0] * size
        for fmu, scales in (variant.fmu_scale if variant else {}).items():
            if fmu not in fmus:
                continue
            for name, factor in scales.items():
                base = params.get(fmu, {}).get(name, start_values(fmus[fmu], name))
                params.setdefault(fmu, {})[name] = ([b * factor for b in base] if isinstance(base, list)
                                                    else base * factor)
        return params

    def apply(self, scenario: Scenario, variant=None) -> Scenario:
        """`scenario` in this regime: the parameters for every instance of each FMU."""
        params = self.parameters(scenario, variant)
        overrides = {("instances", name, "parameters", k): v
                     for name, inst in scenario.instances.items()
                     for k, v in params.get(inst.fmu.stem, {}).items()}
        return scenario.with_overrides(overrides) if overrides else scenario


NOMINAL = Regime("nominal", "the scenario files as they are: the target, gains and friction chosen before any run")


def paper_regime() -> Regime:
    return Regime.load(scenario_dir() / PAPER_REGIME_FILE)


REGIME_NAMES = ("nominal", "paper")
_LOADED: dict[str, Regime] = {}


def named(name: str) -> Regime:
    """The regime of a name (a run context's ``regime`` option: a sweep's ``regime``),
    the paper's file read once per process and version of the file."""
    if name == NOMINAL.name:
        return NOMINAL
    if name != "paper":
        raise CosimError(f"no regime {name!r} (regimes: {', '.join(REGIME_NAMES)})")
    path = scenario_dir() / PAPER_REGIME_FILE
    try:
        st = path.stat()
        key = f"{path}:{st.st_mtime_ns}:{st.st_size}"
    except OSError:  # Regime.load says what is wrong with it
        return paper_regime()
    if key not in _LOADED:
        _LOADED[key] = paper_regime()
    return _LOADED[key]


def all_regimes() -> list[Regime]:
    return [NOMINAL, paper_regime()]
