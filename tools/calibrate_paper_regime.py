#!/usr/bin/env python3
"""Calibrate paper A's regime on EX1 alone, and write scenarios/paper_regime.toml.

Paper A reports EX1 (the robot alone) at 30.36 / 30.04 / 30.19 mm for the three groups
(Table IV); our nominal scenarios give 4.8 mm, inside the 40 mm human region all the
time. The paper leaves open the target's amplitude, speed and spectrum, the SI gains and
the joint friction. This tool keeps the regime's fixed choices (the file's
[fmu_parameters], its target seeding and theta0) and varies one knob, named in the
file's [calibration] table (the controller's K_s), by bisection on its logarithm until
EX1's L2[e], averaged over the groups, equals the paper's average. It then writes the
file again with the knob's value and the per-group result, atomically. EX2-EX4 are
never run here: they stay predictions.

    .venv/bin/python tools/calibrate_paper_regime.py [--check | --header]

--check recomputes EX1 with the file's values and fails if a group is more than 10 %
from Table IV (what the tests run). --header writes the file again from the result and
steps it records, without running: after a change to the header's wording.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from orchestrator import experiments  # noqa: E402
from orchestrator.cosim import atomic_path, load, load_toml, start_values  # noqa: E402
from orchestrator.experiments.regimes import Regime, paper_regime  # noqa: E402
from orchestrator.experiments.report import PAPER_TABLE_IV  # noqa: E402
from orchestrator.experiments.subjects import subject_groups  # noqa: E402

GROUPS = subject_groups()
TOLERANCE = 0.10  # the bound on each group's EX1 against Table IV
ARM_REACH = 0.32 + 0.28  # m, paper A's l1 + l2 (Sec. V-B), exo_arm's defaults


def ex1_errors(regime: Regime) -> dict[str, float]:
    """EX1's L2[e] (m, mean over the two arms) per group in `regime`."""
    out = {}
    for g in GROUPS:
        result = experiments.run(load("EX1").with_overrides({"subjects.group": g}), progress=False, regime=regime)
        out[f"group{g}"] = result.metrics["mean"]["L2_e"]
    return out


def with_knob(regime: Regime, value: float) -> Regime:
    knob = regime.calibration["knob"]
    params = {k: dict(v) for k, v in regime.fmu_parameters.items()}
    current = params.setdefault(knob["fmu"], {}).get(knob["parameter"])
    params[knob["fmu"]][knob["parameter"]] = [value] * len(current) if isinstance(current, list) else value
    return Regime(regime.name, regime.description, regime.target_seeds, regime.seed_base, regime.theta0, params,
                  regime.calibration, regime.source)


def calibrate(regime: Regime, log=print) -> tuple[float, dict, list]:
    cal = regime.calibration
    goal = sum(PAPER_TABLE_IV[f"group{g}"]["EX1"] for g in GROUPS) / len(GROUPS)
    lo, hi = math.log(cal["lo"]), math.log(cal["hi"])
    history = []
    for _ in range(int(cal["iterations"])):
        mid = 0.5 * (lo + hi)
        errors = ex1_errors(with_knob(regime, math.exp(mid)))
        mean = sum(errors.values()) / len(errors)
        history.append((math.exp(mid), mean))
        log(f"  {cal['knob']['parameter']} = {math.exp(mid):.4g}: EX1 L2[e] {mean * 1e3:.2f} mm (goal {goal * 1e3:.2f})")
        if mean > goal:   # a larger gain tracks better: the error falls as the knob rises
            lo = mid
        else:
            hi = mid
    value = float(f"{math.exp(0.5 * (lo + hi)):.4g}")
    return value, ex1_errors(with_knob(regime, value)), history


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return repr(v)


def default_knob_errors(regime: Regime) -> tuple[float, dict]:
    """The knob's FMU default, and EX1 in the regime with it (what calibration changes)."""
    knob = regime.calibration["knob"]
    fmu = next(i.fmu for i in load("EX1").instances.values() if i.fmu.stem == knob["fmu"])
    default = start_values(fmu, knob["parameter"])
    default = default[0] if isinstance(default, list) else default
    return default, ex1_errors(with_knob(regime, default))


def render(regime: Regime, value: float, errors: dict, history: list, default: tuple[float, dict]) -> str:
    cal = regime.calibration
    knob = cal["knob"]
    goal = sum(PAPER_TABLE_IV[f'group{g}']['EX1'] for g in GROUPS) / len(GROUPS)
    target = regime.fmu_parameters.get("target", {})
    fmu = next(i.fmu for i in load("EX1").instances.values() if i.fmu.stem == "target")
    centre, amplitude = start_values(fmu, "centre"), target.get("amplitude", start_values(fmu, "amplitude"))
    corner = [c + amplitude for c in centre]  # the farthest point of the target's box from the shoulder
    nominal = {k: start_values(fmu, k) for k in ("components", "f_min", "f_max")}
    lines = [
        "# Paper A's regime: the choices paper A leaves open, set for every experiment",
        "# (orchestrator/experiments/regimes.py). One knob, [calibration]'s, is fitted on EX1 alone:",
        f"# the mean over the groups of EX1's L2[e] to paper A's Table IV ({goal * 1e3:.2f} mm). This tool",
        "# never runs EX2-EX4. WRITTEN BY tools/calibrate_paper_regime.py: edit the fixed choices or",
        "# [calibration], then run the tool again; it rewrites this file.",
        "#",
        "# Fixed choices (not calibrated):",
        f"# - target: |t - centre| <= {amplitude:g} m per axis about the centre ({centre[0]:g}, {centre[1]:g}) m, "
        f"whose farthest",
        f"#   corner ({corner[0]:g}, {corner[1]:g}) m is {math.hypot(*corner):.3f} m from the shoulder, "
        f"{ARM_REACH - math.hypot(*corner):.3f} m inside the reach l1 + l2 =",
        f"#   {ARM_REACH:g} m (paper A); {target.get('components')} sinusoids per axis between {target.get('f_min')} "
        f"and {target.get('f_max')} Hz (the target FMU's",
        f"#   default: {nominal['components']:g} between {nominal['f_min']} and {nominal['f_max']} Hz); "
        + ("a different seed per group (seed_base + group);" if regime.target_seeds == "per_group"
           else "the scenario's seed for every group;"),
        "# - theta0 = zero: the adaptive estimate starts at 0, as paper A's theta^(0) = 0 (the nominal"
        if regime.theta0 == "zero" else "# - theta0 = model: the adaptive estimate starts at the controller model's",
        "#   regime starts at the controller model's parameters; the variant 'theta0 flipped' swaps them);"
        if regime.theta0 == "zero" else "#   parameters (the variant 'theta0 flipped' swaps them);",
        "# - everything else (joint friction, beta, K_i, N, r, r_safe, the subjects): not set here, the",
        "#   scenarios' own.",
        f"# With the knob at its FMU default ({default[0]:g}) these give EX1 at "
        + " / ".join(f"{e * 1e3:.1f}" for e in default[1].values()) + " mm (groups 1-3).",
        "#",
        f"# Calibrated: {knob['fmu']}.{knob['parameter']} (both axes alike), bisection on its logarithm in "
        f"[{cal['lo']}, {cal['hi']}],",
        f"# {cal['iterations']} steps, to the paper's EX1 average over groups ({goal * 1e3:.2f} mm).",
        "# Steps: " + ", ".join(f"{v:.3g} -> {e * 1e3:.1f} mm" for v, e in history),
        f"# Result: {knob['parameter']} = {value:g}; EX1 L2[e] per group, ours / paper A Table IV (mm):",
        "#   " + ", ".join(f"{g} {errors[g] * 1e3:.2f} / {PAPER_TABLE_IV[g]['EX1'] * 1e3:.2f}" for g in errors),
        "",
        "[regime]",
        f'name = "{regime.name}"',
        f'description = "{regime.description}"',
        f'target_seeds = "{regime.target_seeds}"',
        f"seed_base = {regime.seed_base}",
        f'theta0 = "{regime.theta0}"',
        "",
    ]
    params = with_knob(regime, value).fmu_parameters
    for fmu, table in params.items():
        lines.append(f"[fmu_parameters.{fmu}]")
        lines += [f'"{k}" = {_toml_value(v)}' if "." in k else f"{k} = {_toml_value(v)}" for k, v in table.items()]
        lines.append("")
    lines += ["[calibration]",
              f'knob = {{ fmu = "{knob["fmu"]}", parameter = "{knob["parameter"]}" }}',
              f"lo = {cal['lo']!r}", f"hi = {cal['hi']!r}", f"iterations = {cal['iterations']}",
              "", "[calibration.result]", f"value = {value!r}"]
    lines += [f"EX1_{g} = {errors[g]!r}" for g in errors]
    return "\n".join(lines) + "\n"


def recorded(regime: Regime) -> tuple[list, tuple[float, dict]]:
    """The bisection's steps and the knob's default with its EX1 errors, as the file's
    header records them (rounded as render prints them): what ``--header`` renders again."""
    text = regime.source.read_text()
    steps = re.search(r"^# Steps: (.*)$", text, re.M)
    default = re.search(r"FMU default \(([-\d.e+]+)\) these give EX1 at ([\d. /]+) mm", text)
    if steps is None or default is None:
        raise SystemExit(f"{regime.source}: no recorded steps or default in the header; run the calibration")
    history = [(float(v), float(e) / 1e3) for v, e in re.findall(r"([-\d.e+]+) -> ([\d.]+) mm", steps.group(1))]
    errors = {f"group{g}": float(x) / 1e3 for g, x in zip(GROUPS, default.group(2).split(" / "))}
    return history, (float(default.group(1)), errors)


def check(regime: Regime) -> dict[str, float]:
    """Each group's relative deviation from Table IV, in the file's regime."""
    errors = ex1_errors(regime)
    return {g: e / PAPER_TABLE_IV[g]["EX1"] - 1 for g, e in errors.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="recompute EX1 in the file's regime and compare")
    ap.add_argument("--header", action="store_true", help="write the file again from its recorded result, "
                    "without running (after a change to the header's wording)")
    args = ap.parse_args(argv)
    regime = paper_regime()
    if args.header:
        result = regime.calibration["result"]
        history, default = recorded(regime)
        errors = {k.removeprefix("EX1_"): v for k, v in result.items() if k.startswith("EX1_")}
        with atomic_path(regime.source) as tmp:
            tmp.write_text(render(regime, result["value"], errors, history, default))
        return 0
    if args.check:
        deviations = check(regime)
        for g, d in deviations.items():
            print(f"{g}: EX1 {d:+.1%} from paper A's Table IV")
        return 0 if all(abs(d) <= TOLERANCE for d in deviations.values()) else 1
    print(f"calibrating {regime.source} on EX1")
    value, errors, history = calibrate(regime)
    text = render(regime, value, errors, history, default_knob_errors(regime))
    with atomic_path(regime.source) as tmp:
        tmp.write_text(text)
    load_toml(regime.source)  # what was written reads back
    for g, e in errors.items():
        print(f"{g}: EX1 L2[e] {e * 1e3:.2f} mm, paper {PAPER_TABLE_IV[g]['EX1'] * 1e3:.2f} mm "
              f"({e / PAPER_TABLE_IV[g]['EX1'] - 1:+.1%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
