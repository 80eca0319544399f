#!/usr/bin/env python3
"""Mutation testing as a standing check: `make mutants`.

Each mutant below is one small, plausible bug: a sign, an index, an order of calls, a
metric's definition, a unit. The tool copies the working tree (the files git tracks or
would track: ``git ls-files -co --exclude-standard``, plus the current ``build/``) into
a scratch folder, and for each mutant, one at a time, in that copy only:

1. replaces ``find`` by ``replace`` in ``file``: the text must occur exactly once
   (none: the mutant is **stale**, its target moved; several: **ambiguous**);
2. rebuilds what the file feeds (``make fmus testlibs`` there, against this checkout's
   ``.venv``; Python needs no build);
3. runs the mutant's tests with a timeout. A failing test **kills** it; if all pass it
   **survived**, and a test is missing. A kill by a test marked ``timing_sensitive``
   (it reads the wall clock: under load it can fail unmutated) counts only if that test
   fails again on each of ``RERUNS`` reruns alone; if it passes once, it is set aside
   and the mutant's other tests decide;
4. restores the file.

Before any mutant, the unmutated copy runs every listed test once (the baseline). A
mutant runs only those of its tests that pass there (the table names the others); if none
does it is reported as **baseline fails**, never as killed. The original tree is never
written to.

``--from head`` copies the last commit instead (``git archive HEAD``) plus the files git
does not track yet under ``tests/`` and ``tools/``, and builds everything afresh: for a
working tree that is in the middle of someone's edit.

    .venv/bin/python tools/mutants.py              # every mutant
    .venv/bin/python tools/mutants.py -k stepper   # names containing "stepper" (-k again: or)
    .venv/bin/python tools/mutants.py --list       # the table of mutants, no runs
    .venv/bin/python tools/mutants.py --keep       # keep the scratch copy (its path is printed)

Exit status: 1 if a mutant survived, does not build or is ambiguous, or if the unmutated
copy does not build; 0 otherwise. Stale mutants and those whose tests fail unmutated are
listed, and do not fail the run: their target or their tests are someone else's work in
progress, and the table says so.
"""
from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 420.0  # s per mutant's test run; a run that takes longer counts as killed (timeout)
RERUNS = 2  # a timing-sensitive test's kill is confirmed by failing this many more times alone
NO_TESTS_RAN = 5  # pytest's exit status when every test was deselected


@dataclass
class Mutant:
    name: str
    file: str | tuple[str, ...]  # path in the repository; several: the first that exists
    find: str
    replace: str
    tests: tuple[str, ...]  # pytest node ids or files
    why: str = ""
    files: tuple[str, ...] = field(init=False)

    def __post_init__(self):
        self.files = (self.file,) if isinstance(self.file, str) else tuple(self.file)


# ------------------------------------------------------------------------------ the tests
LAWS = "tests/test_paper_reference_laws.py"
BLF = "tests/test_blf_controller.py"
EST = "tests/test_intention_estimator.py"
HAND = "tests/test_human_hand.py"
ARM_PHYS = "tests/test_exo_arm_physics.py"
TRAJ = "tests/test_trajectory_monolithic.py"
CONTACT = f"{TRAJ}::test_fmu_matches_dop853_through_end_stops_saturation_and_sensor_lag"
PIN = "tests/test_dynamics_pinocchio.py"
MONO = "tests/test_monolithic_ex2.py::test_the_masters_exchange_is_exactly_gauss_seidel"
TOPO = "tests/test_topologies.py"
METRICS = "tests/test_paper_reference_metrics.py"
MASTER = "tests/test_paper_reference_master.py"
ENGINE = "tests/test_engine.py"
SCALING = "tests/test_paper_reference_scaling.py"
BRIDGE_PROTOCOL = "tests/test_hw_bridge_protocol.py"
STATE = "tests/test_instances_and_state.py"
FORGED = "tests/test_hardening_fmus.py::test_a_state_taken_before_initialization_and_relabelled_initialized_is_refused"

BLF_C, EST_C, HAND_C = "fmus/blf_controller/model.c", "fmus/intention_estimator/model.c", "fmus/human_hand/model.c"
ARM_C, CHAIN_C = "fmus/exo_arm/model.c", "fmus/exo_arm/chain.c"
GLUE_C, JOINTS_H = "fmus/common/fmu_glue.c", "fmus/exo_arm/joints.h"
STEPPER_C, MASTER_PY = "orchestrator/cosim/native/stepper.c", "orchestrator/cosim/master.py"
METRICS_PY = "orchestrator/experiments/metrics.py"
SCALING_PY = ("hw_bridge/protocol/scaling.py", "hw_bridge/scaling.py")

MUTANTS = [
    # ---------------------------------------------------------------- region BLF, paper A (16)-(29)
    Mutant("blf_g_sign", BLF_C, "o->g[i] = o->violation ? 0.0 : -o->P * o->dP[i]",
           "o->g[i] = o->violation ? 0.0 : o->P * o->dP[i]", (LAWS, BLF), "g of (28) pushes outwards"),
    Mutant("blf_fe_sign", BLF_C, "+ model - (o->region ? 1.0 : 0.0) * V(f_sensor)[i];",
           "+ model + (o->region ? 1.0 : 0.0) * V(f_sensor)[i];", (LAWS, BLF), "omega f_e added, not cancelled"),
    Mutant("blf_omega_inverted", BLF_C, "+ model - (o->region ? 1.0 : 0.0) * V(f_sensor)[i];",
           "+ model - (o->region ? 0.0 : 1.0) * V(f_sensor)[i];", (LAWS, BLF),
           "omega = 1 inside the human region"),
    Mutant("blf_alpha_sign", BLF_C, "o->alpha[i] = V(xd_ref)[i] - b * o->dP[i];",
           "o->alpha[i] = V(xd_ref)[i] + b * o->dP[i];", (LAWS, BLF), "alpha of (20) climbs the potential"),
    Mutant("blf_Ks_sign", BLF_C, "o->f[i] = o->g[i] - V(K_s)[i] * o->v[i] + model",
           "o->f[i] = o->g[i] + V(K_s)[i] * o->v[i] + model", (LAWS, BLF), "negative damping"),
    Mutant("blf_adaptation_sign", BLF_C, ": S(theta)[j] - V(gamma) * h *", ": S(theta)[j] + V(gamma) * h *",
           (LAWS, BLF), "(24) with the wrong sign"),
    Mutant("blf_dP_chain_rule", BLF_C, "o->dP[i] = V(K_i) * N * fN1 * 2.0 * o->z[i];",
           "o->dP[i] = V(K_i) * N * fN1 * o->z[i];", (LAWS, BLF), "d|z|^2/dz = z, the 2 forgotten"),
    Mutant("blf_d2P_term", BLF_C, "(N - 1) * fN2 * 4.0 * o->z[i] * o->z[j]",
           "(N - 1) * fN2 * 2.0 * o->z[i] * o->z[j]", (LAWS, BLF), "alpha_dot's Hessian off by 2"),
    Mutant("blf_regressor_index", BLF_C, "Y[1][1] = c2 * qddr[0] + s2 * qd[0] * qdr[0];",
           "Y[1][1] = c2 * qddr[0] + s2 * qd[1] * qdr[0];", (LAWS, BLF), "Coriolis column with qd[1]"),
    Mutant("blf_jinv_index", BLF_C, "o->Jinv[1][0] = -o->J[1][0] / det;", "o->Jinv[1][0] = -o->J[0][1] / det;",
           (LAWS, BLF), "J^-1 with a transposed entry"),
    Mutant("blf_singular_floor", BLF_C, "if (fabs(det) < SINGULAR_DET) det = det < 0.0 ? -SINGULAR_DET : SINGULAR_DET;",
           "if (fabs(det) < SINGULAR_DET) det = SINGULAR_DET;", (LAWS,), "the floor loses det's sign"),
    # ---------------------------------------------------------------- tan-BLF, paper B (23)-(29)
    Mutant("tan_K1_sign", BLF_C, "w[i] = -cs * V(K1)[i] * o->z[i] + V(xd_ref)[i];",
           "w[i] = cs * V(K1)[i] * o->z[i] + V(xd_ref)[i];", (LAWS, BLF), "(23) drives e1 outwards"),
    Mutant("tan_beta1_lambda", BLF_C, "b1 = cos(M_PI_VALUE * hi * e2sq", "b1 = cos(M_PI_VALUE * lo * e2sq",
           (LAWS, BLF), "beta1 with lambda_min"),
    Mutant("tan_Tb_ratio", BLF_C, "- b2 / b1 * sum_b[i];", "- b1 / b2 * sum_b[i];", (LAWS, BLF),
           "(29)'s beta2/beta1 upside down"),
    Mutant("tan_c_hat_sign", BLF_C, "o->c_rate[i] = -V(Gamma)[i] * (sigma * ci - phi[i]",
           "o->c_rate[i] = -V(Gamma)[i] * (sigma * ci + phi[i]", (LAWS, BLF), "c^ law with the wrong sign"),
    Mutant("tan_omega_decay", BLF_C, "omega = V(omega_a) / ((t + 1.0) * (t + 1.0))", "omega = V(omega_a) / (t + 1.0)",
           (LAWS,), "Definition 5.1's 1/(t+1)^2 read as 1/(t+1)"),
    Mutant("tan_phi_swapped", BLF_C, "phi[0] = nthd;\n    phi[1] = nqd * nth;", "phi[0] = nth;\n    phi[1] = nqd * nthd;",
           (LAWS, BLF), "Phi_1, Phi_2 with |vartheta| and |vartheta'| swapped"),
    # ---------------------------------------------------------------- estimator, A (7)-(9), B (12)-(19)
    Mutant("est_force_sign", EST_C, "F = -V(f_sensor)[i];", "F = V(f_sensor)[i];", (LAWS, EST),
           "the papers' f_e / F_m as +f_sensor"),
    Mutant("est_goal_forcing_sign", EST_C, "double b = xd + (V(K_e)[i] * x + V(f_sensor)[i]) / V(B_e)[i];",
           "double b = xd + (V(K_e)[i] * x - V(f_sensor)[i]) / V(B_e)[i];", (LAWS, EST),
           "(8) integrated with +f_e"),
    Mutant("est_goal_decay", EST_C, "* exp(-rate * h);", "* exp(-h / rate);", (LAWS, EST),
           "K_e/B_e read as a time constant"),
    Mutant("est_K_sign", EST_C, "next.K[i] = clamp(S(K)[i] - V(gamma_K) * x * a.e * h",
           "next.K[i] = clamp(S(K)[i] + V(gamma_K) * x * a.e * h", (LAWS, EST), "(13) with the wrong sign"),
    Mutant("est_B_uses_x", EST_C, "next.B[i] = clamp(S(B)[i] - V(gamma_B) * xd * a.e * h",
           "next.B[i] = clamp(S(B)[i] - V(gamma_B) * x * a.e * h", (LAWS, EST), "(12) with x for xdot"),
    Mutant("est_joint_solve", EST_C, "den = 1.0 + B * a.q;", "den = 1.0;", (LAWS, EST),
           "(14) and (19) not solved together"),
    Mutant("est_xi_sgn", EST_C, "sgn(xd - xr_rate)", "sgn(xd)", (LAWS,), "(15)'s sgn of xdot alone"),
    Mutant("est_td_hat_Kdot", EST_C, "* t) * Kdot / (K * K);", "* t) * Kdot / K;", (LAWS,),
           "d/dt (F_d / K^) with K^' / K^"),
    # ---------------------------------------------------------------- human_hand: delay buffer, A(1)
    Mutant("hand_delay_off_by_one", HAND_C, "s = seen_sample(c, k - S(delay_samples));",
           "s = seen_sample(c, k - S(delay_samples) + 1);", (HAND,), "one sample short of the delay"),
    Mutant("hand_delay_truncated", HAND_C, "S(delay_samples) = (int)floor(V(visual_delay) / V(solver_step) + 0.5);",
           "S(delay_samples) = (int)floor(V(visual_delay) / V(solver_step));", (HAND,),
           "0.12 / 0.001 = 119.99999999999999 truncated"),
    Mutant("hand_record_slot", HAND_C, "TargetSample *s = &S(seen)[j % DELAY_CAPACITY];",
           "TargetSample *s = &S(seen)[(j + 1) % DELAY_CAPACITY];", (HAND,), "written one slot ahead"),
    Mutant("hand_prediction_sign", HAND_C, "p[i] = s->t[i] + D * s->td[i]", "p[i] = s->t[i] - D * s->td[i]",
           (HAND,), "extrapolates backwards"),
    Mutant("hand_Kv_sign", HAND_C, "(-V(K_p) * e - V(K_v) * ed + V(K_a) * a[i])",
           "(-V(K_p) * e + V(K_v) * ed + V(K_a) * a[i])", (HAND,), "A(1)'s velocity gain flipped"),
    # ---------------------------------------------------------------- exo_arm: model and chain
    Mutant("arm_cuff_on_arm_sign", ARM_C, "for (k = 0; k < M; k++) tau[i] += e->kin.J[k][i] * e->f_cuff[k];",
           "for (k = 0; k < M; k++) tau[i] -= e->kin.J[k][i] * e->f_cuff[k];", (ARM_PHYS, TRAJ),
           "the arm feels -J^T f"),
    Mutant("arm_stop_damping_sign", JOINTS_H, "fmax(0.0, k * (V(joint_q_min)[i] - q) - d * qd)",
           "fmax(0.0, k * (V(joint_q_min)[i] - q) + d * qd)", (ARM_PHYS, CONTACT),
           "the lower stop's damping pumps energy"),
    Mutant("arm_stop_pulls_in", JOINTS_H, "if (q > V(joint_q_max)[i]) return fmin(0.0, -k * (q - V(joint_q_max)[i]) - d * qd);",
           "if (q > V(joint_q_max)[i]) return -k * (q - V(joint_q_max)[i]) - d * qd;", (ARM_PHYS, CONTACT),
           "the upper stop also pulls in"),
    Mutant("arm_friction_inside_saturation", ARM_C,
           "tau[i] = e->tau_applied[i] - e->viscous[i] - e->coulomb[i] + e->stop[i];",
           "tau[i] = saturate(V(tau)[i] - e->viscous[i] - e->coulomb[i], V(joint_tau_max)[i]) + e->stop[i];",
           (ARM_PHYS, CONTACT), "friction taken out before the motor's clamp"),
    Mutant("glue_derived_state_unchecked", GLUE_C,
           "if (st <= fmi2Warning && past_init) st = fmu_worst(st, check_derived(t));",
           "if (0 && past_init) st = fmu_worst(st, check_derived(t));", (FORGED,),
           "a state taken before initialization and relabelled initialized is taken (issue 24)"),
    Mutant("target_sines_not_derived", "fmus/target/model.c", "    draw_sines(c);\n    if (V(kind) == KIND_TABLE) {",
           "    if (V(kind) == KIND_TABLE) {", (FORGED,),
           "target's restored state is not checked against the seed's sines: the forgery of issue 24 steps"),
    Mutant("glue_restored_state_keeps_scratch", GLUE_C, "memcpy(&c->core, &snap->core, sizeof c->core);\n"
           "    c->generation++;", "memcpy(&c->core, &snap->core, sizeof c->core);", (STATE,),
           "a restored state's first RK4 stage takes the passive part of the state left behind"),
    Mutant("arm_sensor_lag_skipped", ARM_C, "(V(sensor_lag) > 0.0 ? S(x)[IX_FLAG + k] : e->f_cuff[k])", "(e->f_cuff[k])",
           (CONTACT,), "the declared sensor lag not applied"),
    Mutant("arm_sensor_lag_rate", ARM_C, "(e.f_cuff[k] - x[IX_FLAG + k]) / V(sensor_lag)",
           "(e.f_cuff[k] - x[IX_FLAG + k]) / (0.5 * V(sensor_lag))", (CONTACT,),
           "the lag's time constant halved"),
    Mutant("arm_hand_gravity_sign", ARM_C, "/ V(hand_mass) + V(gravity)[k];", "/ V(hand_mass) - V(gravity)[k];",
           (TRAJ,), "gravity lifts the 5-DOF arm's hand"),
    Mutant("chain_planar_jacobian", CHAIN_C, "k->J[0][i] = -(k->pe[1] - k->ow[i][1]);",
           "k->J[0][i] = (k->pe[1] - k->ow[i][1]);", (PIN,), "z x r with a lost sign"),
    Mutant("chain_planar_coriolis", CHAIN_C, "c[i][1] = qd[i] * v[i][2];", "c[i][1] = -qd[i] * v[i][2];", (PIN,),
           "velocity-product term of the planar ABA"),
    Mutant("chain_planar_gravity", CHAIN_C, "a0[1] = -ch->gravity[0];", "a0[1] = ch->gravity[0];", (PIN,),
           "in-plane gravity of the planar ABA flipped"),
    Mutant("chain_jdot_cross", CHAIN_C, "cross(w, z, t1);", "cross(z, w, t1);", (PIN,),
           "Jdot qd's angular acceleration term (5-DOF)"),
    # ---------------------------------------------------------------- the master
    Mutant("stepper_step_before_set", STEPPER_C,
           "            CHECK(push(&slots[j], signals), CALL_SET);\n"
           "            CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n",
           "            CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n"
           "            CHECK(push(&slots[j], signals), CALL_SET);\n", (MONO, MASTER),
           "Gauss-Seidel steps each FMU before setting its inputs: a one-step input delay"),
    Mutant("stepper_get_before_step", STEPPER_C,
           "            CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n"
           "            CHECK(pull(&slots[j]), CALL_GET);\n",
           "            CHECK(pull(&slots[j]), CALL_GET);\n"
           "            CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n", (MONO, MASTER),
           "Gauss-Seidel reads outputs before the step"),
    Mutant("stepper_jacobi_get_first", STEPPER_C,
           "        for (j = 0; j < n_slots; j++) CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n"
           "        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);\n",
           "        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);\n"
           "        for (j = 0; j < n_slots; j++) CHECK(slots[j].do_step(slots[j].instance, t, h, 1), CALL_STEP);\n",
           (MASTER,), "Jacobi reads outputs before stepping"),
    Mutant("master_py_step_before_push", MASTER_PY,
           "        for b in bindings:\n            b.push()\n            b.step(t, h)\n            b.pull()\n",
           "        for b in bindings:\n            b.step(t, h)\n            b.push()\n            b.pull()\n",
           (MASTER, f"{ENGINE}::test_a_registered_backend_is_found_by_name_and_runs_under_the_master"),
           "the Python copy's Gauss-Seidel with a one-step input delay"),
    Mutant("master_py_jacobi_pull_first", MASTER_PY,
           "        for b in bindings:\n            b.step(t, h)\n        for b in bindings:\n            b.pull()\n",
           "        for b in bindings:\n            b.pull()\n        for b in bindings:\n            b.step(t, h)\n",
           (MASTER,), "the Python copy's Jacobi reads outputs before stepping"),
    Mutant("master_init_one_pass", MASTER_PY, "for sweep in range(max(2, len(bindings) + 1)):",
           "for sweep in range(1):", (MASTER,),
           "the Python copy propagates initial values once: a feedback loop's inputs stay at their start values"),
    Mutant("stepper_init_one_pass", STEPPER_C, "limit = n_slots + 1 > 2 ? n_slots + 1 : 2", "limit = 1",
           (MASTER,), "initial values propagated once, in the orchestrator and the scenario FMU alike"),
    Mutant("stepper_init_two_passes", STEPPER_C, "limit = n_slots + 1 > 2 ? n_slots + 1 : 2", "limit = 2",
           (f"{MASTER}::test_nor_are_two_ex3_without_fade_in_takes_three",),
           "two fixed passes, as the scenario FMU made before issue 25"),
    # ---------------------------------------------------------------- metrics
    Mutant("metric_l2_per_sample", METRICS_PY, "np.trapezoid(_norm(signal) ** 2, time) / span",
           "np.trapezoid(_norm(signal) ** 2, time) / len(time)", (METRICS,), "1/T read as 1/N"),
    Mutant("metric_final_window_first", METRICS_PY, "[time >= time[-1] - window - 1e-12]",
           "[time <= time[0] + window + 1e-12]", (METRICS,), "e_F over the first 2 s"),
    Mutant("metric_peak_componentwise", METRICS_PY, "return float(np.max(_norm(signal)))",
           "return float(np.max(np.abs(signal)))", (METRICS,), "U_m as the largest component"),
    Mutant("metric_error_against_reference", METRICS_PY, "e = np.asarray(x) - np.asarray(target)",
           "e = np.asarray(x) - np.asarray(x_ref)", (METRICS,), "L2[e] against the arm's own reference"),
    Mutant("metric_D_sign", METRICS_PY, "mean_abs(np.asarray(f_hat) - np.asarray(f_sensor))",
           "mean_abs(np.asarray(f_hat) + np.asarray(f_sensor))", (METRICS,), "D with the old sign convention"),
    Mutant("metric_human_region_flag", METRICS_PY, "robot = np.asarray(region) >= 0.5",
           "robot = np.asarray(region) < 0.5", (METRICS,), "the region flag read the other way round"),
    # ---------------------------------------------------------------- the bridge's units
    Mutant("scaling_gear_divides", SCALING_PY, "self.rated_joint = [t * n for t, n in",
           "self.rated_joint = [t / n for t, n in", (SCALING, BRIDGE_PROTOCOL), "motor torque / gear"),
    Mutant("scaling_percent", SCALING_PY, "return permille * self.rated_joint[joint] / 1000.0",
           "return permille * self.rated_joint[joint] / 100.0", (SCALING, BRIDGE_PROTOCOL),
           "per-cent for per-mille"),
    Mutant("scaling_truncates", SCALING_PY, "return _fit(round(tau / self.rated_joint[joint] * 1000.0)",
           "return _fit(int(tau / self.rated_joint[joint] * 1000.0)", (SCALING, BRIDGE_PROTOCOL),
           "the torque truncated, not rounded"),
    Mutant("scaling_counts_inverted", SCALING_PY, "return counts / self.counts_per_rad[joint]",
           "return counts * (1.0 / self.counts_per_rad[joint]) * 4.0", (SCALING, BRIDGE_PROTOCOL),
           "quadrature counted twice"),
]


# ------------------------------------------------------------------------------ machinery
def tree_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return [f for f in out.stdout.splitlines() if f and (ROOT / f).is_file()]


def make_scratch(dest: Path, source: str = "worktree") -> None:
    if source == "head":
        archive = subprocess.run(["git", "archive", "--format=tar", "HEAD"], cwd=ROOT, capture_output=True, check=True)
        subprocess.run(["tar", "-x", "-C", str(dest)], input=archive.stdout, check=True)
        new = subprocess.run(["git", "ls-files", "-o", "--exclude-standard", "--", "tests", "tools"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.split()
        files = [f for f in new if (ROOT / f).is_file()]
    else:
        files = tree_files()
    for rel in files:
        target = dest / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, target)
    if source != "head" and (ROOT / "build").is_dir():  # mtimes kept: make rebuilds only what changed
        shutil.copytree(ROOT / "build", dest / "build", symlinks=True)


def venv() -> Path:
    return Path(os.environ.get("VENV", ROOT / ".venv")).resolve()


def env_for(scratch: Path) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    env.update(PYTHONPATH=str(scratch), EXO_COSIM_FMU_DIR=str(scratch / "build" / "fmus"),
               EXO_COSIM_LIB_DIR=str(scratch / "build" / "lib"), EXO_COSIM_SCENARIO_DIR=str(scratch / "scenarios"),
               PYTHONDONTWRITEBYTECODE="1")
    return env


def build(scratch: Path) -> tuple[bool, str]:
    v = venv()
    # -o: never remake the venv stamp from the scratch copy (that would reinstall the package from it)
    cmd = ["make", "-s", "-C", str(scratch), f"VENV={v}", "-o", f"{v}/.installed", "fmus", "testlibs"]
    proc = subprocess.run(cmd, env=env_for(scratch), capture_output=True, text=True)
    return proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]


def run_tests(scratch: Path, tests, timeout: float) -> tuple[str, str, float]:
    """('pass' | 'fail' | 'timeout', first failing test or note, seconds)."""
    cmd = [str(venv() / "bin" / "python"), "-m", "pytest", "-x", "-q", "-rf", "-p", "no:cacheprovider",
           "-W", "ignore", *tests]
    start = time.monotonic()
    try:
        proc = subprocess.run(cmd, cwd=scratch, env=env_for(scratch), capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout", f"over {timeout:.0f} s", time.monotonic() - start
    seconds = time.monotonic() - start
    if proc.returncode in (0, NO_TESTS_RAN):
        return "pass", "", seconds
    out = proc.stdout + proc.stderr
    failed = re.findall(r"^(?:FAILED|ERROR) (\S+)", out, re.M)
    return "fail", (failed[0] if failed else out.strip().splitlines()[-1] if out.strip() else f"rc {proc.returncode}"), \
        seconds


def timing_sensitive(scratch: Path, tests) -> set[str]:
    """The node ids among tests marked timing_sensitive (pyproject.toml's markers)."""
    cmd = [str(venv() / "bin" / "python"), "-m", "pytest", "--collect-only", "-q", "-m", "timing_sensitive",
           "-p", "no:cacheprovider", *tests]
    proc = subprocess.run(cmd, cwd=scratch, env=env_for(scratch), capture_output=True, text=True)
    return {line.strip() for line in proc.stdout.splitlines() if "::" in line}


def confirmed_run(scratch: Path, tests, timeout: float, sensitive: set[str]) -> tuple[str, str]:
    """run_tests, but a failure of a timing-sensitive test is rerun alone RERUNS times: it
    kills only if it fails every time; else it is deselected and the other tests run."""
    set_aside: list[str] = []
    while True:
        deselect = [a for t in set_aside for a in ("--deselect", t)]
        result, note, _ = run_tests(scratch, [*tests, *deselect], timeout)
        aside = f" (set aside, passed on a rerun: {', '.join(set_aside)})" if set_aside else ""
        if result != "fail" or note not in sensitive:
            return result, note + aside
        if all(run_tests(scratch, [note], timeout)[0] != "pass" for _ in range(RERUNS)):
            return result, f"{note} (timing-sensitive, failed {RERUNS + 1} times){aside}"
        set_aside.append(note)


def target_of(scratch: Path, m: Mutant) -> Path | None:
    for rel in m.files:
        if (scratch / rel).is_file():
            return scratch / rel
    return None


def judge(scratch: Path, m: Mutant, baseline: dict, timeout: float, sensitive: set[str]) -> dict:
    row = {"name": m.name, "target": m.files[0], "status": "", "by": "", "seconds": 0.0}
    path = target_of(scratch, m)
    if path is None:
        row.update(status="stale", by="target file not found")
        return row
    row["target"] = str(path.relative_to(scratch))
    text = path.read_text()
    count = text.count(m.find)
    if count != 1:
        row.update(status="stale" if count == 0 else "ambiguous", by=f"target text found {count} times")
        return row
    usable = [t for t in m.tests if baseline.get(t, ("pass",))[0] == "pass"]
    skipped = [t for t in m.tests if t not in usable]
    if not usable:
        row.update(status="baseline fails", by=", ".join(skipped))
        return row
    start = time.monotonic()
    path.write_text(text.replace(m.find, m.replace))
    try:
        ok, log = build(scratch) if path.suffix in (".c", ".h") else (True, "")
        if not ok:
            last = log.strip().splitlines()[-1] if log.strip() else ""
            row.update(status="invalid", by=f"does not build: {last}")
        else:
            result, note = confirmed_run(scratch, usable, timeout, sensitive)
            if skipped:
                note += f" (not run, failing unmutated: {', '.join(skipped)})"
            row.update(status={"pass": "SURVIVED", "fail": "killed", "timeout": "killed (timeout)"}[result], by=note)
    finally:
        path.write_text(text)  # restored; its new mtime makes make rebuild it before the next mutant
    row["seconds"] = time.monotonic() - start
    return row


def print_table(rows) -> None:
    widths = [max(len(str(r[k])) for r in rows + [dict(name="mutant", target="target", status="status", by="by",
                                                       seconds="s")]) for k in ("name", "target", "status")]
    print(f"{'mutant':<{widths[0]}}  {'target':<{widths[1]}}  {'status':<{widths[2]}}  {'s':>6}  killed by / note")
    for r in rows:
        secs = f"{r['seconds']:6.1f}" if isinstance(r["seconds"], float) else f"{r['seconds']:>6}"
        print(f"{r['name']:<{widths[0]}}  {r['target']:<{widths[1]}}  {r['status']:<{widths[2]}}  {secs}  {r['by']}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("-k", dest="patterns", action="append", default=[],
                    help="only mutants whose name contains this (given again: any of them)")
    ap.add_argument("--list", action="store_true", help="list the mutants and their tests, run nothing")
    ap.add_argument("--keep", action="store_true", help="keep the scratch copy")
    ap.add_argument("--timeout", type=float, default=TIMEOUT, help="seconds per mutant's tests")
    ap.add_argument("--from", dest="source", choices=("worktree", "head"), default="worktree",
                    help="copy the working tree (default) or the last commit")
    args = ap.parse_args(argv)
    chosen = [m for m in MUTANTS if not args.patterns or any(p in m.name for p in args.patterns)]
    if args.list:
        for m in chosen:
            print(f"{m.name:<32} {m.files[0]:<40} {' '.join(m.tests)}\n{'':<32} {m.why}")
        print(f"{len(chosen)} mutants")
        return 0
    t0 = time.monotonic()
    scratch = Path(tempfile.mkdtemp(prefix="exo-mutants-"))
    try:
        print(f"scratch copy: {scratch}", flush=True)
        make_scratch(scratch, args.source)
        ok, log = build(scratch)
        if not ok:
            print("the unmutated copy does not build:\n" + log)
            return 1
        baseline = {}
        tests = list(dict.fromkeys(t for m in chosen for t in m.tests))
        for t in tests:  # one at a time, so that a broken file marks only its own mutants
            baseline[t] = run_tests(scratch, [t], args.timeout)
            status, note, secs = baseline[t]
            print(f"baseline {t}: {status} {note} ({secs:.1f} s)", flush=True)
        sensitive = timing_sensitive(scratch, [t for t in tests if baseline[t][0] == "pass"])
        if sensitive:
            print(f"timing-sensitive, a kill by them is rerun: {len(sensitive)} tests", flush=True)
        rows = []
        for m in chosen:
            row = judge(scratch, m, baseline, args.timeout, sensitive)
            rows.append(row)
            print(f"  {row['name']}: {row['status']} {row['by']} ({row['seconds']:.1f} s)", flush=True)
        build(scratch)
        print()
        print_table(rows)
        counts = {}
        for r in rows:
            counts[r["status"]] = counts.get(r["status"], 0) + 1
        total = time.monotonic() - t0
        print(f"\n{len(rows)} mutants: " + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) +
              f"; run time {total:.0f} s ({total / 60:.1f} min) in all")
        failing = [r for r in rows if r["status"] in ("SURVIVED", "invalid", "ambiguous")]
        return 1 if failing else 0
    finally:
        if args.keep:
            print(f"kept {scratch}")
        else:
            shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
