"""The subjects' profile maps, ``[profile_maps]`` of data/paper_a.toml.

A deficit map is linear in a subject's FIM deficit d = 126 - FIM: ``linear`` gives each
human_hand parameter as [base, slope] (base + slope d), ``round`` a multiple to round it
to where a sweep sets it. ``fim_deficit`` is the one map of the project: the subjects of
scenarios/subjects.toml follow it (tests/test_subjects.py), and a sweep sets a subject by
its d through it (``map = {"instances.human_*" = "fim_deficit"}``, through the
extension's ``parameter_maps``).

A variant's map changes a subject's profile: ``set`` (constants), ``deficit_map`` (a
deficit map) with ``deficit`` (that map's profile at this d) or ``deficit_from`` (the
subject's d recovered from this parameter by the map) and ``slopes`` (the map's bases,
these slopes), and ``floor`` (lower bounds).
"""
from __future__ import annotations

FIM_MAX = 126              # the FIM's maximum score: d = FIM_MAX - FIM
FIM_DEFICIT = "fim_deficit"


def deficit_maps(maps: dict) -> dict[str, dict[str, tuple]]:
    """The deficit maps among `maps`: name -> {parameter: (base, slope, round or None)}."""
    return {name: {p: (float(base), float(slope), spec.get("round", {}).get(p))
                   for p, (base, slope) in spec["linear"].items()}
            for name, spec in maps.items() if "linear" in spec}


def deficit_profile(maps: dict, d: float, name: str = FIM_DEFICIT) -> dict[str, float]:
    """The human_hand parameters of a subject of deficit `d` by the deficit map `name`
    (not rounded: a sweep rounds what it sets)."""
    return {p: base + slope * d for p, (base, slope, _) in deficit_maps(maps)[name].items()}


def profile_map(spec: dict, maps: dict):
    """A variant's map (module docstring) as a function of one human_hand profile."""
    lines = deficit_maps(maps)[spec["deficit_map"]] if "deficit_map" in spec else {}

    def apply(profile: dict) -> dict:
        p = dict(profile)
        p.update(spec.get("set", {}))
        if "deficit" in spec:
            p.update({name: base + slope * spec["deficit"] for name, (base, slope, _) in lines.items()})
        if "deficit_from" in spec:
            base, slope, _ = lines[spec["deficit_from"]]
            d = (p[spec["deficit_from"]] - base) / slope
            for name, s in spec["slopes"].items():
                p[name] = lines[name][0] + s * d
        for name, low in spec.get("floor", {}).items():
            p[name] = max(low, p[name])
        return p
    return apply
