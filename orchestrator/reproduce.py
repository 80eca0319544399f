"""``exo-cosim reproduce``: paper A's EX1-EX4 for the three groups, beside the paper's
Tables III and IV, plus the sensitivity variants that decide the shape of the results.

Writes into the output folder: ``metrics.json`` (``{"EX1": {"group1": {...}}}``),
``report.md`` with the tables and figures, one run folder per experiment of group 1
(results, metadata, figure), and the summary figures."""
from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from . import experiments
from .figures import bar_figure
from .recorder import atomic_path, git_revision, write_json
from .scenario import load

EXPERIMENTS = ("EX1", "EX2", "EX3", "EX4")
GROUPS = (1, 2, 3)
# paper A, Table III (average over groups; error in m, control input in A)
PAPER_TABLE_III = {"EX1": (0.03036, 2.1444), "EX2": (0.04227, 1.8993), "EX3": (0.03664, 1.9102),
                   "EX4": (0.03655, 1.9085)}
# paper A, Table IV (average tracking error of each group, m)
PAPER_TABLE_IV = {"group1": {"EX1": 0.03036, "EX2": 0.04227, "EX3": 0.03664, "EX4": 0.03655},
                  "group2": {"EX1": 0.03004, "EX2": 0.04425, "EX3": 0.0385, "EX4": 0.03555},
                  "group3": {"EX1": 0.03019, "EX2": 0.04223, "EX3": 0.03781, "EX4": 0.03583}}


def _impaired(profile: dict) -> dict:
    """Three times the FIM deficit of subjects.toml's linear map (d -> 3 d)."""
    p = dict(profile)
    d = (p["visual_delay"] - 0.110) / 0.005
    p.update(visual_delay=0.110 + 0.015 * d, visual_noise=0.0005 + 0.0006 * d,
             strength=max(0.05, 1 - 0.09 * d), motor_noise=0.05 + 0.03 * d, tremor_amplitude=0.3 * d)
    return p


def _healthy(profile: dict) -> dict:
    """No deficit: d = 0 in subjects.toml's map, and no tremor."""
    p = dict(profile)
    p.update(visual_delay=0.110, visual_noise=0.0005, strength=1.0, motor_noise=0.05, tremor_amplitude=0.0)
    return p


def _has_human_region(params: dict) -> bool:
    return params.get("r", 0.04) > 0


V = experiments.Variant
VARIANTS = [
    V("baseline", "the scenario files as they are"),
    V("r=0.01", "human region radius 0.01 m (EX2-EX4)", {"blf_controller": {"r": 0.01}}, only_if=_has_human_region),
    V("r=0.06", "human region radius 0.06 m (EX2-EX4)", {"blf_controller": {"r": 0.06}}, only_if=_has_human_region),
    V("Ks low", "K_s = 15 N.s/m (a quarter of the default)", {"blf_controller": {"K_s": [15.0, 15.0]}}),
    V("Ks high", "K_s = 240 N.s/m (four times the default)", {"blf_controller": {"K_s": [240.0, 240.0]}}),
    V("healthy", "subjects without deficit (d = 0)", profile_map=_healthy),
    V("impaired", "subjects three times as impaired (d -> 3 d)", profile_map=_impaired),
    V("friction off", "no joint friction", {"exo_arm": {"joint.viscous": [0.0, 0.0], "joint.coulomb": [0.0, 0.0]}}),
    V("friction high", "joint friction x10 (viscous 0.2 N.m.s/rad, Coulomb 1 N.m)",
      {"exo_arm": {"joint.viscous": [0.2, 0.2], "joint.coulomb": [1.0, 1.0]}}),
]


def run_table(variant, *, progress: bool, out_dir: Path | None = None) -> dict:
    """{EX: {groupN: {metric: mean over arms, ..., "arms": {role: {...}}}}}."""
    table = {}
    jobs = [(ex, g) for ex in EXPERIMENTS for g in GROUPS]
    for ex, g in tqdm(jobs, desc=f"reproduce [{variant.name}]", unit="run", disable=not progress, leave=False):
        scenario = load(ex).with_overrides({"subjects.group": g})
        run_dir = out_dir / "runs" / ex if (out_dir is not None and g == 1) else None
        result = experiments.run(scenario, out_dir=run_dir, progress=False, variant=variant)
        entry = dict(result.metrics["mean"])
        entry["arms"] = result.metrics["arms"]
        entry["subjects"] = result.subjects
        table.setdefault(ex, {})[f"group{g}"] = entry
    return table


def averaged(table: dict, key: str) -> dict[str, float]:
    return {ex: float(np.mean([table[ex][g][key] for g in table[ex]])) for ex in table}


def shape(table: dict) -> dict[str, dict[str, bool]]:
    """Paper A's shape under both error definitions: EX1 best, EX2 worst, EX3 and EX4
    between, and EX1 with the highest effort."""
    out = {}
    tau = averaged(table, "L2_tau")
    for key in ("L2_e", "L2_e_ref"):
        e = averaged(table, key)
        out[key] = {
            "EX1 best": e["EX1"] < min(e["EX2"], e["EX3"], e["EX4"]),
            "EX2 worst": e["EX2"] > max(e["EX1"], e["EX3"], e["EX4"]),
            "EX3, EX4 between": all(e["EX1"] < e[x] < e["EX2"] for x in ("EX3", "EX4")),
            "EX1 most effort": tau["EX1"] > max(tau["EX2"], tau["EX3"], tau["EX4"]),
        }
    return out


def reproduce(out_dir: Path, *, progress: bool = True, variants: list | None = None) -> dict:
    """Run everything and write metrics.json, report.md and the figures. Returns the tables."""
    out_dir = Path(out_dir)
    variants = VARIANTS if variants is None else variants
    tables = {}
    for variant in tqdm(variants, desc="variants", unit="variant", disable=not progress or len(variants) == 1):
        tables[variant.name] = run_table(variant, progress=progress,
                                         out_dir=out_dir if variant.name == "baseline" else None)
    base = tables["baseline"]
    write_json(out_dir / "metrics.json", base)
    write_json(out_dir / "sensitivity.json", {k: v for k, v in tables.items() if k != "baseline"})
    bar_figure(out_dir / "tracking_error.png", _scaled(base, "L2_e", 1e3), "L2_e", "L2[e] against the target [mm]",
               "Tracking error per experiment and group", {k: v[0] for k, v in PAPER_TABLE_III.items()})
    bar_figure(out_dir / "control_effort.png", base, "L2_tau", "L2[tau] [N.m]", "Control effort",
               {k: v[1] for k, v in PAPER_TABLE_III.items()})
    with atomic_path(out_dir / "report.md") as tmp:
        tmp.write_text(report(tables, variants))
    return tables


def _scaled(table, key, factor):
    return {ex: {g: {key: v[key] * factor} for g, v in groups.items()} for ex, groups in table.items()}


def format_table_iii(table: dict) -> str:
    e, er, tau = averaged(table, "L2_e"), averaged(table, "L2_e_ref"), averaged(table, "L2_tau")
    um = averaged(table, "U_m")
    rows = ["| experiment | L2[e] vs target (mm) | L2[e] vs own reference (mm) | L2[tau] (N.m) | U_m (N.m) "
            "| paper A error (mm) | paper A input (A) |", "|---|---|---|---|---|---|---|"]
    for ex in table:
        rows.append(f"| {ex} | {e[ex] * 1e3:.3f} | {er[ex] * 1e3:.3f} | {tau[ex]:.4f} | {um[ex]:.3f} "
                    f"| {PAPER_TABLE_III[ex][0] * 1e3:.2f} | {PAPER_TABLE_III[ex][1]:.4f} |")
    return "\n".join(rows)


def format_table_iv(table: dict) -> str:
    rows = ["| group | " + " | ".join(f"{ex} ours / paper (mm)" for ex in table) + " |",
            "|---|" + "---|" * len(table)]
    for g in PAPER_TABLE_IV:
        cells = [f"{table[ex][g]['L2_e'] * 1e3:.3f} / {PAPER_TABLE_IV[g][ex] * 1e3:.2f}" for ex in table]
        rows.append(f"| {g} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def format_console(table: dict) -> str:
    """The table printed by the CLI: ours beside paper A's Table III, both error definitions."""
    e, er, tau = averaged(table, "L2_e"), averaged(table, "L2_e_ref"), averaged(table, "L2_tau")
    lines = [f"{'':5s} {'L2[e] target':>13s} {'L2[e] ref':>10s} {'L2[tau]':>9s} | {'paper err':>9s} {'paper in':>8s}",
             f"{'':5s} {'(mm)':>13s} {'(mm)':>10s} {'(N.m)':>9s} | {'(mm)':>9s} {'(A)':>8s}"]
    for ex in table:
        lines.append(f"{ex:5s} {e[ex] * 1e3:13.3f} {er[ex] * 1e3:10.3f} {tau[ex]:9.4f} | "
                     f"{PAPER_TABLE_III[ex][0] * 1e3:9.2f} {PAPER_TABLE_III[ex][1]:8.4f}")
    lines.append("per group, L2[e] against the target, ours / paper (mm):")
    for g in PAPER_TABLE_IV:
        lines.append(f"  {g}: " + "  ".join(f"{ex} {table[ex][g]['L2_e'] * 1e3:.3f}/{PAPER_TABLE_IV[g][ex] * 1e3:.1f}"
                                            for ex in table))
    return "\n".join(lines)


def report(tables: dict, variants) -> str:
    base = tables["baseline"]
    sh = shape(base)
    viol = sum(table[ex][g]["barrier_violations"] for table in tables.values() for ex in table for g in table[ex])
    out = [f"# Paper A, EX1-EX4 reproduced\n\ngit revision `{git_revision()}`. Every number below comes from "
           "this run; nothing was tuned on EX2-EX4. Errors are averaged over both arms of a run and over the "
           "three groups.\n",
           "## Table III: average tracking error and control effort\n", format_table_iii(base), "",
           "The paper's control input is motor current (A); ours is joint torque (N.m). Only the ordering "
           "can be compared.\n",
           "## Table IV: tracking error per group (against the target)\n", format_table_iv(base), "",
           "## Does paper A's shape hold?\n",
           "| check | against the target | against each arm's own reference (A(6)/(9)) |", "|---|---|---|"]
    for check in sh["L2_e"]:
        out.append(f"| {check} | {'yes' if sh['L2_e'][check] else 'no'} | {'yes' if sh['L2_e_ref'][check] else 'no'} |")
    out += ["", f"Barrier violations over every run of every variant: {viol}.\n",
            "## Sensitivity: what the shape depends on\n",
            "L2[e] against the target (mm) / against the own reference (mm) / L2[tau] (N.m), averaged over "
            "groups and arms.\n",
            "| variant | " + " | ".join(EXPERIMENTS) + " | EX1 best | EX2 worst | EX1 most effort |",
            "|---|" + "---|" * (len(EXPERIMENTS) + 3)]
    for v in variants:
        t = tables[v.name]
        e, er, tau = averaged(t, "L2_e"), averaged(t, "L2_e_ref"), averaged(t, "L2_tau")
        s = shape(t)
        cells = [f"{e[x] * 1e3:.2f} / {er[x] * 1e3:.2f} / {tau[x]:.3f}" for x in EXPERIMENTS]
        flags = [f"{'yes' if s['L2_e'][c] else 'no'} ({'yes' if s['L2_e_ref'][c] else 'no'})"
                 for c in ("EX1 best", "EX2 worst", "EX1 most effort")]
        out.append(f"| {v.name}: {v.description} | " + " | ".join(cells) + " | " + " | ".join(flags) + " |")
    out += ["", "Flags: against the target (against the own reference).\n",
            "## Figures\n", "![tracking error](tracking_error.png)\n", "![control effort](control_effort.png)\n"]
    for ex in EXPERIMENTS:
        out.append(f"{ex}, group 1 (paths, errors, interaction forces; like paper A's Figs. 7, 9 and 10):\n\n"
                   f"![{ex}](runs/{ex}/figure.png)\n")
    out += ["## What we find, and why\n", findings(tables)]
    return "\n".join(out) + "\n"


def findings(tables: dict) -> str:
    """The observations, with the numbers of this run. The 'why' is the models' structure."""
    def e(variant, ex, key="L2_e"):
        return averaged(tables[variant], key)[ex] * 1e3 if variant in tables else float("nan")

    def tau(variant, ex):
        return averaged(tables[variant], "L2_tau")[ex] if variant in tables else float("nan")

    base = tables["baseline"]
    frac = np.mean([base[ex][g]["fraction_in_human_region"] for ex in ("EX2", "EX3", "EX4") for g in base[ex]])
    master = np.mean([base[ex][g]["arms"]["master"]["L2_e"] for ex in ("EX3", "EX4") for g in base[ex]]) * 1e3
    follower = np.mean([base[ex][g]["arms"]["follower"]["L2_e"] for ex in ("EX3", "EX4") for g in base[ex]]) * 1e3
    follower_ref = np.mean([base[ex][g]["arms"]["follower"]["L2_e_ref"] for ex in ("EX3", "EX4")
                            for g in base[ex]]) * 1e3
    text = [
        f"- **Errors are millimetres, not centimetres** ({e('baseline', 'EX2'):.2f} mm in EX2 against the "
        "paper's 42 mm). The arm, cuff and controller are honest models with SI gains; the paper's arm is "
        "driven in motor current with K_s = 0.1. Only orderings compare.",
        f"- **Joint friction decides EX1.** The robot alone tracks to {e('baseline', 'EX1'):.2f} mm with the "
        f"default Coulomb friction of 0.1 N.m, to {e('friction off', 'EX1'):.3f} mm without friction (its "
        "model is then exact), and to "
        f"{e('friction high', 'EX1'):.1f} mm with ten times the friction. The BLF law has no friction term, so "
        "the Coulomb torque is fought by the K_s damping term alone.",
        f"- **With a subject, the error is smaller than the robot's alone** (EX2 {e('baseline', 'EX2'):.2f} mm "
        f"against EX1 {e('baseline', 'EX1'):.2f} mm), so EX1 is not the best: the subject's muscle force tracks "
        "the target too and helps overcome the friction, and the paper's premise that the robot alone is the "
        f"better tracker does not hold for these models. Without friction, EX1 is the best "
        f"({e('friction off', 'EX1'):.3f} mm against {e('friction off', 'EX2'):.2f} mm in EX2).",
        f"- **Effort:** EX1 uses L2[tau] = {tau('baseline', 'EX1'):.3f} N.m against {tau('baseline', 'EX2'):.3f} "
        f"N.m in EX2. A subject's delayed, noisy force is partly fought by the robot's damping term, which "
        f"costs torque; only healthy subjects ({tau('healthy', 'EX2'):.3f} N.m in EX2) need less torque than the "
        "robot alone, as the paper reports. More impaired subjects cost more "
        f"({tau('impaired', 'EX2'):.3f} N.m).",
        f"- **Against the target, the follower is worse than the master** in EX3 and EX4 ({follower:.2f} mm "
        f"against {master:.2f} mm), because its robot tracks the master's end effector (EX3) or t_hat (EX4) "
        f"instead of the target and inherits the master's error. Against its own reference (A(6)/(9)) the "
        f"follower's error is {follower_ref:.2f} mm; this is where the paper's ordering comes closest.",
        f"- **The human-region radius changes nothing here**: the errors stay below 0.01 m, so every arm "
        f"spends {frac:.0%} of EX2-EX4 inside the human region at r = 0.01, 0.04 and 0.06 m alike. The radius "
        "would matter for larger errors (higher friction, a weaker arm, a faster target).",
        f"- **K_s moves every error together** (EX2: {e('Ks low', 'EX2'):.2f} / {e('baseline', 'EX2'):.2f} / "
        f"{e('Ks high', 'EX2'):.2f} mm for K_s = 15 / 60 / 240 N.s/m).",
    ]
    return "\n".join(text) + "\n"
