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

    .venv/bin/python tools/calibrate_paper_regime.py [--check]

--check recomputes EX1 with the file's values and fails if a group is more than 10 %
from Table IV (what the tests run).
"""
from __future__ import annotations

import argparse
import math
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
    lines = [
        "# Paper A's regime: the choices the paper leaves open, set so that EX1 (the robot alone)",
        "# lands on the paper's Table IV, with errors of centimetres in which the human region",
        "# (r = 0.04 m), the robot region and the barrier at r_safe = 0.08 m are all reached.",
        "# WRITTEN BY tools/calibrate_paper_regime.py: edit the fixed choices or [calibration],",
        "# then run the tool again; it rewrites this file.",
        "#",
        "# Fixed choices (not calibrated; chosen on EX1 only, before EX2-EX4 were run in this regime):",
        "# - target: amplitude 0.10 m per axis (the reachable workspace about the centre (0.15, 0.40) m",
        "#   stays 0.04 m short of the stretched arm), 8 sinusoids per axis between 0.2 and 1.0 Hz",
        "#   (the nominal spectrum x4), a different seed per group (seed_base + group);",
        "# - theta0 = zero: the adaptive estimate starts at 0, as in paper A (the nominal regime",
        "#   starts at the controller model's parameters; the variant 'theta0 flipped' swaps them);",
        "# - joint friction, beta, K_i, N and the subjects as in the nominal scenarios.",
        f"# With the knob at its FMU default ({default[0]:g}) these give EX1 at "
        + " / ".join(f"{e * 1e3:.1f}" for e in default[1].values()) + " mm (groups 1-3): the",
        "# controller is too stiff for the paper's errors, whose gains act on motor current (K_s = 0.1).",
        "#",
        f"# Calibrated: {knob['fmu']}.{knob['parameter']} (both axes alike), bisection on its logarithm in "
        f"[{cal['lo']}, {cal['hi']}],",
        f"# {cal['iterations']} steps, to the paper's EX1 average over groups "
        f"({sum(PAPER_TABLE_IV[f'group{g}']['EX1'] for g in GROUPS) / len(GROUPS) * 1e3:.2f} mm).",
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


def check(regime: Regime) -> dict[str, float]:
    """Each group's relative deviation from Table IV, in the file's regime."""
    errors = ex1_errors(regime)
    return {g: e / PAPER_TABLE_IV[g]["EX1"] - 1 for g, e in errors.items()}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="recompute EX1 in the file's regime and compare")
    args = ap.parse_args(argv)
    regime = paper_regime()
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
