"""The report of ``reproduce``: our tables beside paper A's Tables III and IV, paper
A's shape under both error definitions, the sensitivity table, and the findings.

Every finding is a named check evaluated on this run's numbers and printed as holds /
does not hold, with its figures; a finding whose variant did not run is "not
evaluated". The explanation beside a finding is the models' structure, which does not
change with the numbers; the claim itself is always computed."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..cosim import git_revision
from .experiment import paper_data

EXPERIMENTS = ("EX1", "EX2", "EX3", "EX4")
_PAPER = paper_data("paper_a")
# paper A, Table III (average over groups): (error in m, control input in A)
PAPER_TABLE_III = {ex: (v["error"], v["input"]) for ex, v in _PAPER["table_iii"].items()}
# paper A, Table IV (average tracking error of each group, m)
PAPER_TABLE_IV = _PAPER["table_iv"]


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


def mechanism(table: dict) -> dict:
    """How much of paper A's region mechanism a table's runs used (EX2-EX4, where the
    human region has a radius): per run and overall."""
    runs = {f"{ex} {g}": table[ex][g] for ex in ("EX2", "EX3", "EX4") if ex in table for g in table[ex]}
    robot = max((r["fraction_in_robot_region"] for r in runs.values()), default=0.0)
    switches = sum(r["region_switches"] for r in runs.values())
    return {"runs": runs, "max_fraction_in_robot_region": robot, "region_switches": switches,
            "max_fraction_past_r_safe": max((r.get("fraction_past_r_safe", 0.0) for r in runs.values()), default=0.0),
            "max_barrier_used": max((r.get("barrier_used", 0.0) for r in runs.values()), default=0.0),
            "exercised": robot > 0.01 and switches > 0}


def format_mechanism(table: dict) -> str:
    m = mechanism(table)
    rows = ["| run | in human region | in robot region | past r_safe | omega switches | barrier used |",
            "|---|---|---|---|---|---|"]
    for name, r in m["runs"].items():
        rows.append(f"| {name} | {r['fraction_in_human_region']:.1%} | {r['fraction_in_robot_region']:.1%} | "
                    f"{r.get('fraction_past_r_safe', 0.0):.2%} | {r['region_switches']} | "
                    f"{r.get('barrier_used', float('nan')):.0%} |")
    verdict = ("**exercised**: the arms leave the human region and omega switches" if m["exercised"] else
               "**not exercised**: the arms stay inside the human region (under 1 % of any run outside it, "
               "or no switch), so the region switch, the barrier term g and the cancellation of A(28)-(29) "
               "never act")
    rows += ["", f"Paper A's region mechanism in this regime: {verdict} (largest share of a run in the robot "
             f"region {m['max_fraction_in_robot_region']:.1%}, {m['region_switches']} switches in all, largest "
             f"share past r_safe {m['max_fraction_past_r_safe']:.2%}, largest share of the barrier used "
             f"{m['max_barrier_used']:.0%})."]
    return "\n".join(rows)


def format_shape(table: dict) -> list[str]:
    sh = shape(table)
    out = ["| check | against the target | against each arm's own reference (A(6)/(9)) |", "|---|---|---|"]
    for check in sh["L2_e"]:
        out.append(f"| {check} | {'yes' if sh['L2_e'][check] else 'no'} | {'yes' if sh['L2_e_ref'][check] else 'no'} |")
    return out


def format_sensitivity(tables: dict, variants) -> list[str]:
    out = ["L2[e] against the target (mm) / against the own reference (mm) / L2[tau] (N.m), averaged over "
           "groups and arms.\n",
           "| variant | " + " | ".join(EXPERIMENTS) + " | EX1 best | EX2 worst | EX1 most effort |",
           "|---|" + "---|" * (len(EXPERIMENTS) + 3)]
    for v in variants:
        if v.name not in tables:
            continue
        t = tables[v.name]
        e, er, tau = averaged(t, "L2_e"), averaged(t, "L2_e_ref"), averaged(t, "L2_tau")
        s = shape(t)
        cells = [f"{e[x] * 1e3:.2f} / {er[x] * 1e3:.2f} / {tau[x]:.3f}" for x in EXPERIMENTS]
        flags = [f"{'yes' if s['L2_e'][c] else 'no'} ({'yes' if s['L2_e_ref'][c] else 'no'})"
                 for c in ("EX1 best", "EX2 worst", "EX1 most effort")]
        out.append(f"| {v.name}: {v.description} | " + " | ".join(cells) + " | " + " | ".join(flags) + " |")
    out += ["", "Flags: against the target (against the own reference).\n"]
    return out


def report(tables: dict, variants, regimes) -> str:
    """The whole report.md: `tables` is regime name -> variant name -> table."""
    out = [f"# Paper A, EX1-EX4 reproduced\n\ngit revision `{git_revision()}`. Every number below comes from "
           "this run. Two regimes run the same scenarios: "
           + "; ".join(f"**{r.name}**, {r.description}" for r in regimes)
           + ". The paper regime was calibrated on EX1 alone (its file's header says how); EX2-EX4 are "
           "predictions in both. Errors are averaged over both arms of a run and over the three groups.\n",
           "## Table III: average tracking error and control effort\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", format_table_iii(tables[r.name]["baseline"]), ""]
    out += ["The paper's control input is motor current (A); ours is joint torque (N.m). Only the ordering "
            "can be compared.\n", "## Table IV: tracking error per group (against the target)\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", format_table_iv(tables[r.name]["baseline"]), ""]
    out += ["## Does paper A's shape hold?\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", *format_shape(tables[r.name]["baseline"]), ""]
    out += ["## Is paper A's region mechanism exercised?\n",
            "Per run of EX2-EX4 (r = 0.04 m, r_safe = 0.08 m): the share of time inside the human region, in the "
            "robot region (omega = 1) and past r_safe, how often omega switches, and the largest share of the "
            "barrier's radius the tracking error reached.\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", format_mechanism(tables[r.name]["baseline"]), ""]
    viol = sum(t[ex][g]["barrier_violations"] for reg in tables.values() for t in reg.values() for ex in t
               for g in t[ex])
    out += [f"Barrier violations over every run of every variant and regime: {viol} samples.\n",
            "## Sensitivity: what the shape depends on\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", *format_sensitivity(tables[r.name], variants)]
    out += ["## Figures\n"]
    for r in regimes:
        prefix = "" if r.name == "nominal" else f"{r.name}_regime/"
        out += [f"### {r.name} regime\n", f"![tracking error]({prefix}tracking_error.png)\n",
                f"![control effort]({prefix}control_effort.png)\n"]
        for ex in EXPERIMENTS:
            out.append(f"{ex}, group 1 (paths, errors, interaction forces; like paper A's Figs. 7, 9 and 10):\n\n"
                       f"![{ex}]({prefix}runs/{ex}/figure.png)\n")
    out += ["## What we find, and why\n",
            "Each finding is checked on this run's numbers, in each regime: **holds**, **does not hold**, or "
            "*not evaluated* when the variant it needs did not run.\n"]
    for r in regimes:
        out += [f"### {r.name} regime\n", format_findings(findings(tables[r.name]))]
    return "\n".join(out) + "\n"


@dataclass(frozen=True)
class Finding:
    """A named check on this run's numbers."""
    name: str
    claim: str
    holds: bool | None  # None: a variant it needs did not run
    figures: str
    why: str


def findings(tables: dict) -> list[Finding]:
    """Every finding, evaluated on `tables` (variant name -> reproduce table)."""
    def e(variant, ex, key="L2_e"):
        return averaged(tables[variant], key)[ex] * 1e3

    def tau(variant, ex):
        return averaged(tables[variant], "L2_tau")[ex]

    def check(name, claim, needs, test, figures, why):
        if not all(v in tables for v in needs):
            return Finding(name, claim, None, f"needs the variants {', '.join(needs)}", why)
        return Finding(name, claim, bool(test()), figures(), why)

    base = tables["baseline"]
    humans = ("EX2", "EX3", "EX4")
    frac = lambda t: np.mean([t[ex][g]["fraction_in_human_region"] for ex in humans for g in t[ex]])  # noqa: E731

    def arm_mean(role, key="L2_e"):
        return np.mean([base[ex][g]["arms"][role][key] for ex in ("EX3", "EX4") for g in base[ex]]) * 1e3

    return [
        check("millimetres", "Errors are millimetres, not the paper's centimetres: every L2[e] is below 10 mm",
              ["baseline"], lambda: max(e("baseline", ex) for ex in EXPERIMENTS) < 10.0,
              lambda: "L2[e] " + " / ".join(f"{e('baseline', ex):.2f}" for ex in EXPERIMENTS)
              + " mm (EX1-EX4) against the paper's " + " / ".join(f"{PAPER_TABLE_III[ex][0] * 1e3:.1f}"
                                                                for ex in EXPERIMENTS) + " mm",
              "the arm, cuff and controller are honest models with SI gains; the paper's arm is driven in "
              "motor current with K_s = 0.1. Only orderings compare."),
        check("friction decides EX1", "Joint friction orders EX1's error: no friction < default < ten times",
              ["baseline", "friction off", "friction high"],
              lambda: e("friction off", "EX1") < e("baseline", "EX1") < e("friction high", "EX1"),
              lambda: f"EX1 {e('friction off', 'EX1'):.3f} / {e('baseline', 'EX1'):.2f} / "
                      f"{e('friction high', 'EX1'):.1f} mm (off / default / x10)",
              "the BLF law has no friction term, so the Coulomb torque is fought by the K_s damping term alone; "
              "without friction the controller's model is exact."),
        check("a subject helps", "With a subject the error is smaller than the robot's alone (EX2 < EX1)",
              ["baseline"], lambda: e("baseline", "EX2") < e("baseline", "EX1"),
              lambda: f"EX2 {e('baseline', 'EX2'):.2f} mm, EX1 {e('baseline', 'EX1'):.2f} mm",
              "the subject's muscle force tracks the target too and helps overcome the friction; paper A's "
              "premise that the robot alone is the better tracker then fails."),
        check("EX1 best without friction", "Without friction EX1 is the best of EX1-EX4",
              ["friction off"], lambda: e("friction off", "EX1") < min(e("friction off", x) for x in humans),
              lambda: "friction off: " + " / ".join(f"{e('friction off', ex):.3f}" for ex in EXPERIMENTS)
              + " mm (EX1-EX4)",
              "with an exact model the robot alone follows the target to numerical precision, while a "
              "subject's delayed, noisy force disturbs it."),
        check("EX1 least effort", "EX1 uses less torque than EX2 (the paper: the most)",
              ["baseline"], lambda: tau("baseline", "EX1") < tau("baseline", "EX2"),
              lambda: f"L2[tau] EX1 {tau('baseline', 'EX1'):.3f} N.m, EX2 {tau('baseline', 'EX2'):.3f} N.m",
              "a subject's delayed, noisy force is partly fought by the robot's damping term, which costs torque."),
        check("healthy subjects save torque", "Healthy subjects need less torque than the robot alone",
              ["baseline", "healthy"], lambda: tau("healthy", "EX2") < tau("baseline", "EX1"),
              lambda: f"L2[tau] EX2 healthy {tau('healthy', 'EX2'):.3f} N.m, EX1 {tau('baseline', 'EX1'):.3f} N.m",
              "a subject without deficit adds force in phase with the target, which the robot then need not "
              "supply."),
        check("impairment costs torque", "More impaired subjects cost more torque (EX2)",
              ["baseline", "impaired"], lambda: tau("impaired", "EX2") > tau("baseline", "EX2"),
              lambda: f"L2[tau] EX2 impaired {tau('impaired', 'EX2'):.3f} N.m, baseline "
                      f"{tau('baseline', 'EX2'):.3f} N.m",
              "longer delays, more noise and tremor give more force for the damping term to fight."),
        check("the follower inherits", "Against the target the follower is worse than the master (EX3, EX4)",
              ["baseline"], lambda: arm_mean("follower") > arm_mean("master"),
              lambda: f"follower {arm_mean('follower'):.2f} mm, master {arm_mean('master'):.2f} mm; "
                      f"follower against its own reference {arm_mean('follower', 'L2_e_ref'):.2f} mm",
              "the follower's robot tracks the master's end effector (EX3, A(6)) or t_hat (EX4, A(9)) instead "
              "of the target and inherits the master's error."),
        check("region never left", "The arms never leave the human region, at r = 0.01, 0.04 and 0.06 m alike",
              ["baseline", "r=0.01", "r=0.06"],
              lambda: min(frac(tables[v]) for v in ("baseline", "r=0.01", "r=0.06")) == 1.0,
              lambda: "time in the human region (EX2-EX4): " + " / ".join(
                  f"{frac(tables[v]):.1%}" for v in ("r=0.01", "baseline", "r=0.06")) + " at r = 0.01 / 0.04 / 0.06 m",
              "the region switch, the barrier term and the cancellation of A(28)-(29) act only outside the "
              "human region; while it holds, paper A's region mechanism is not exercised."),
        check("K_s moves errors together", "A lower K_s raises every error and a higher one lowers it",
              ["baseline", "Ks low", "Ks high"],
              lambda: all(e("Ks low", ex) > e("baseline", ex) > e("Ks high", ex) for ex in EXPERIMENTS),
              lambda: "EX2 " + " / ".join(f"{e(v, 'EX2'):.2f}" for v in ("Ks low", "baseline", "Ks high"))
              + " mm for K_s = 15 / 60 / 240 N.s/m",
              "K_s is the damping of the error dynamics of A(16)-(29) in every experiment."),
    ]


def format_findings(items: list[Finding]) -> str:
    lines = []
    for f in items:
        verdict = {True: "**holds**", False: "**does not hold**", None: "*not evaluated*"}[f.holds]
        lines.append(f"- {f.claim}: {verdict} ({f.figures}). Why: {f.why}")
    return "\n".join(lines) + "\n"
