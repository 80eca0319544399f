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
   **survived**, and a test is missing (property tests run without shrinking there:
   EXO_COSIM_MUTANTS, tests/conftest.py). A kill by a test marked ``timing_sensitive``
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
BIM_C, BIM_FMU_C = "fmus/blf_controller/bimanual.c", "fmus/blf_controller/bimanual_fmu.c"
RELKIN_C, DUAL_C = "fmus/common/relkin.c", "fmus/exo_arm/dual.c"
SYSTEM_C = "orchestrator/cosim/native/system/system_fmu.c"

BIM = "tests/test_bimanual_law.py"
BIM_RANDOM = f"{BIM}::test_the_fmu_is_the_papers_law_over_random_states"
BIM_SAFE = f"{BIM}::test_initial_errors_outside_the_theorems_bounds_start_the_safe_mode"
BIM_HOLD = f"{BIM}::test_the_constraint_hold_acts_off_the_reduced_dynamics"
BIM_IMP = f"{BIM}::test_the_conventional_baseline_is_paper_bs_impedance_with_the_same_force_loop"
BIM_SAT = f"{BIM}::test_tau_max_clamps_the_law_on_both_sides"
RELKIN = "tests/test_relative_kinematics.py"
RELKIN_SOLVE = f"{RELKIN}::test_the_solver_pivots_past_a_zero_leading_entry"
DUAL_PLANT = "tests/test_exo_dual_plant.py"
DUAL_LAW = f"{DUAL_PLANT}::test_the_contact_force_is_the_penalty_law"
DUAL_THICK = f"{DUAL_PLANT}::test_the_contact_acts_only_within_the_board_thickness"
DUAL_STIFF = f"{DUAL_PLANT}::test_the_contact_stiffness_limit_is_both_arms_effective_masses"
DUAL_HELD = "tests/test_exo_dual_monolithic.py::test_held_contact_sliding_with_friction"
LIMB = "tests/test_human_limb_impedance.py"
LIMB_EQ6 = f"{LIMB}::test_the_force_is_paper_b_eq_6_of_the_sampled_hand"
LIMB_LAP = f"{LIMB}::test_the_lap_takes_paper_b_completion_time"
LIMB_DK = f"{LIMB}::test_the_variable_stiffness_is_seeded_and_bounded"
LIMB_END = f"{LIMB}::test_after_the_laps_x_e_stands_still_and_the_force_on_it_vanishes"
LIMB_MOVING = f"{LIMB}::test_the_force_is_eq_6_about_a_moving_target_with_a_varying_stiffness"
HARD = "tests/test_hardening_fmus.py"
TAMPERED = f"{HARD}::test_a_tampered_serialized_state_is_refused_naming_the_field"
OTHER_FMU_STATE = f"{HARD}::test_a_state_with_another_guid_is_refused"
STATE_BOUNDS = f"{HARD}::test_a_restored_parameter_beyond_either_bound_is_refused_naming_it"
STATE_BEFORE_INIT = f"{HARD}::test_a_state_before_initialization_with_an_offset_is_refused"
MASTER_ALGO = f"{MASTER}::test_every_loop_is_the_documented_algorithm"
MASTER_FINAL_PUSH = f"{MASTER}::test_after_initialization_every_input_equals_its_sources_output"
EXPORT = "tests/test_fmu_export.py"
EX3_T0_TEST = f"{EXPORT}::test_ex3_without_fade_in_is_the_runs_from_t0_to_the_end"
OPEN_INIT = f"{EXPORT}::test_open_inputs_set_in_initialization_mode_give_the_runs_trace"
OPEN_BETWEEN = f"{EXPORT}::test_an_input_set_between_steps_reaches_the_outputs_at_once"
EXPORT_JACOBI = f"{EXPORT}::test_a_jacobi_scenario_is_the_runs_bit_for_bit"
SCALING_PY = ("hw_bridge/protocol/scaling.py", "hw_bridge/scaling.py")

TRANSPORT_C, BUSCYCLE_C, WATCHDOGS_C = "hw_bridge/core/transport.c", "hw_bridge/core/buscycle.c", "hw_bridge/core/watchdogs.c"
PACER_C, ARMSLOT_C, CLOCK_C = "hw_bridge/core/pacer.c", "hw_bridge/core/armslot.c", "hw_bridge/core/clock.c"
DEVICE_C = "hw_bridge/core/device.c"
DEVICE_TESTS = "tests/test_hil_core_device.py"
DEVICE_ENCODE = f"{DEVICE_TESTS}::test_the_force_frame_is_cantools_encoding_of_the_sensors_dbc"
DEVICE_ODD = f"{DEVICE_TESTS}::test_the_force_frame_is_cantools_encoding_on_odd_layouts"
DEVICE_RUN = "tests/test_hil_core_run.py::test_the_core_and_the_python_cycle_give_the_same_run_to_the_bit"
DEVICE_FAULT = "tests/test_hil_core_run.py::test_each_fault_trips_the_core_as_it_trips_the_python_cycle[sensor_spike]"
HCB = "tests/test_hil_core_bus.py"
HCB_SYNC = f"{HCB}::test_sync_counter_runs_1_to_the_overflow_over_more_than_one_overflow"
HCB_MOTION = f"{HCB}::test_motion_and_due_status_are_the_current_cycles_and_status_only_when_due"
HCB_WRONG = f"{HCB}::test_wrong_length_is_counted_and_not_taken"
HCB_LATE = f"{HCB}::test_a_late_frame_misses_its_cycle_and_is_dropped_at_the_next_send"
HCB_PAST = f"{HCB}::test_a_cycle_collected_after_its_deadline_takes_nothing_and_its_answers_are_dropped"
HCB_EMCY = f"{HCB}::test_emcy_is_parsed_in_its_cycle"
HCB_ECHO = f"{HCB}::test_own_ids_are_dropped_as_echoes"
HCB_HEARTBEATS = f"{HCB}::test_drive_heartbeats_time_state_and_longest_gap"
HCB_HEARTBEAT = f"{HCB}::test_bridge_heartbeat_by_its_period_after_sync_and_rpdos"
HCB_COLLECT = f"{HCB}::test_collect_waits_for_its_deadline_and_not_past_it"
HCB_FAILED_SEND = f"{HCB}::test_a_failed_send_is_reported_with_its_errno_and_the_cycle_returns_at_once"
HCB_INIT = f"{HCB}::test_an_initializing_cycle_waits_its_deadline_and_is_not_counted_missed"
HCB_TO_PYTHON = f"{HCB}::test_core_frames_reach_python_can_field_by_field"
HCB_BYTES = f"{HCB}::test_core_datagrams_are_python_cans_pack_message_byte_for_byte"
HCB_TO_CORE = f"{HCB}::test_python_can_frames_reach_the_core_field_by_field"
HCB_JUNK = f"{HCB}::test_a_datagram_that_is_no_frame_is_an_error_not_a_crash"
HCB_SOCKETCAN = f"{HCB}::test_socketcan_frames_pack_and_unpack_as_struct_can_frame"
HCB_SOCKETCAN_REFUSES = f"{HCB}::test_socketcan_refuses_remote_frames_and_short_buffers"
HCW = "tests/test_hil_core_watchdogs.py"
WD_CYCLES = f"{HCW}::test_the_core_watchdogs_do_what_safety_py_does_cycle_by_cycle"
WD_LONG = f"{HCW}::test_a_healthy_bus_with_a_stalling_and_jumping_sensor_matches_over_long_runs"
WD_NONFINITE = f"{HCW}::test_a_non_finite_torque_is_rejected_as_safety_py_rejects_it"
WD_EMCY_KEPT = f"{HCW}::test_a_cycle_with_exactly_the_emcy_the_core_keeps_trips_on_their_codes_alone"
WD_RING_FULL = f"{HCW}::test_a_full_ring_counts_what_it_drops_and_never_overwrites"
WD_DECODE = f"{HCW}::test_the_core_decodes_each_signal_as_cantools_does_bit_for_bit"
HCA = "tests/test_hil_core_arm.py"
PACER_RULES = f"{HCA}::test_the_core_pacer_keeps_rt_pacers_miss_and_skip_rules"
PACER_DEADLINE = f"{HCA}::test_the_core_pacers_deadline_and_sync_offsets_are_rt_pacers"
CORE_CLOCK = f"{HCA}::test_the_core_clock_is_perf_counters"
ARM_PERMILLE = f"{HCA}::test_the_slot_sends_jointscalings_per_mille_rounded_half_to_even_until_the_trip"
ARM_OUT = f"{HCA}::test_the_slot_publishes_the_measurement_by_jointscaling_and_planar_fk_bit_for_bit"
ARM_MISSED = f"{HCA}::test_the_slot_counts_its_longest_run_of_missed_cycles"
ARM_STOP = f"{HCA}::test_a_trip_sends_the_stop_cycles_that_reach_the_bus_then_ends_the_loop"
ARM_ATTEMPTS = f"{HCA}::test_a_stop_on_a_failing_bus_ends_after_the_attempts_and_status_every_sync_is_taken"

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
           "            CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n",
           "            CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n"
           "            CHECK(push(&slots[j], signals), CALL_SET);\n", (MONO, MASTER),
           "Gauss-Seidel steps each FMU before setting its inputs: a one-step input delay"),
    Mutant("stepper_get_before_step", STEPPER_C,
           "            CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n"
           "            CHECK(pull(&slots[j]), CALL_GET);\n",
           "            CHECK(pull(&slots[j]), CALL_GET);\n"
           "            CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n", (MONO, MASTER),
           "Gauss-Seidel reads outputs before the step"),
    Mutant("stepper_jacobi_get_first", STEPPER_C,
           "        for (j = 0; j < n_slots; j++) CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n"
           "        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);\n",
           "        for (j = 0; j < n_slots; j++) CHECK(pull(&slots[j]), CALL_GET);\n"
           "        for (j = 0; j < n_slots; j++) CHECK(step_slot(&slots[j], t, h), CALL_STEP);\n",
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
    # ================================================================ the last round's C code (issue 30)
    # ---------------------------------------------------------------- bimanual law, paper B (23), (27)-(33)
    Mutant("bim_e1_sign", BIM_C, "out->e1[i] = in->X1[i] - in->X1d[i];\n    ne1 = norm2",
           "out->e1[i] = in->X1d[i] - in->X1[i];\n    ne1 = norm2", (BIM_RANDOM,), "e1 = X1d - X1"),
    Mutant("bim_K1_sign", BIM_C, "rhs[i] = -out->cos1 * p->K1[i] * out->e1[i]", "rhs[i] = out->cos1 * p->K1[i] * out->e1[i]",
           (BIM_RANDOM,), "(23) drives e1 outwards"),
    Mutant("bim_e2_index", BIM_C, "out->e2[i] = in->qd[IDX1[i]] - out->theta[i];",
           "out->e2[i] = in->qd[i] - out->theta[i];", (BIM_RANDOM,), "e2 from joints 1, 2 instead of q1's 2, 3"),
    Mutant("bim_theta_dot_first_sample", BIM_C, "theta_dot[i] = s->have_prev && h > 0.0 ?",
           "theta_dot[i] = h > 0.0 ?", (BIM_RANDOM,), "Phi_1 at the first sample from a zero previous vartheta"),
    Mutant("bim_phi_qd_partial", BIM_C, "nqd = norm2(in->qd, BIM_N);", "nqd = norm2(in->qd, BIM_N1);",
           (BIM_RANDOM,), "Property 5.1's |qd| over q1's two joints only"),
    Mutant("bim_beta2_lambda", BIM_C, "out->beta2 = cos2(PI * p->lambda_min", "out->beta2 = cos2(PI * p->lambda_max",
           (BIM_RANDOM,), "beta_2 with lambda_max"),
    Mutant("bim_Ta_J1_untransposed", BIM_C, "jte += J1[k * BIM_N1 + i] * out->e1[k];",
           "jte += J1[i * BIM_N1 + k] * out->e1[k];", (BIM_RANDOM,), "(28) with J1 e1 for J1^T e1"),
    Mutant("bim_Ta_cos_times", BIM_C, "-out->beta1 * jte / out->cos1", "-out->beta1 * jte * out->cos1", (BIM_RANDOM,),
           "(28)'s 1/cos^2 as cos^2"),
    Mutant("bim_adaptation_sign", BIM_C, "rate = -p->Gamma[k] * (sigma * s->c_hat[k] - out->Phi[k]",
           "rate = -p->Gamma[k] * (sigma * s->c_hat[k] + out->Phi[k]", (BIM_RANDOM,), "c_hat' with the wrong sign"),
    Mutant("bim_tau_f_sign", BIM_C, "out->tau_f = p->lambda_d - p->Kf * (in->lambda - p->lambda_d);",
           "out->tau_f = p->lambda_d + p->Kf * (in->lambda - p->lambda_d);", (BIM_RANDOM,), "(32) as positive feedback"),
    Mutant("bim_force_row", BIM_C, "out->tau[k] = out->tau_m[k] + in->Jh[k] * out->tau_f;",
           "out->tau[k] = out->tau_m[k] + in->Jh[BIM_N + k] * out->tau_f;", (BIM_RANDOM,),
           "the force term on a tilt row of dh/dq, not the normal"),
    Mutant("bim_e2_bound_sqrt", BIM_C, "return p->rho / sqrt(fmax(p->lambda_max, 1.0));",
           "return p->rho / fmax(p->lambda_max, 1.0);", (BIM_RANDOM, BIM_SAFE), "the bound without its square root"),
    Mutant("bim_margin_squared", BIM_C, "out->e1_margin = 1.0 - ne1 / p->eps;",
           "out->e1_margin = 1.0 - ne1 * ne1 / (p->eps * p->eps);", (BIM_RANDOM,),
           "barrier_margin as 1 - |e1|^2 / eps^2"),
    Mutant("bim_impedance_rate_sign", BIM_C, "F[i] = -B_d[i] * (x1d - in->X1d_dot[i])",
           "F[i] = -B_d[i] * (x1d + in->X1d_dot[i])", (BIM_IMP,), "the baseline damps X1' + X1d'"),
    Mutant("bim_fmu_hold_normal", BIM_FMU_C, "for (r = 1; r < BIM_L; r++) {", "for (r = 0; r < BIM_L; r++) {",
           (BIM_HOLD,), "the constraint hold also on the normal row (it fights the force loop)"),
    Mutant("bim_fmu_hold_damping_sign", BIM_FMU_C, "+ V(D_h)[r - 1] * rate;", "- V(D_h)[r - 1] * rate;", (BIM_HOLD,),
           "the hold's damping pumps the tilt"),
    Mutant("bim_fmu_safe_not_latched", BIM_FMU_C, "return S(safe) ? S(safe) : why;", "return why;", (BIM_SAFE,),
           "the safe mode ends when the errors come back inside"),
    Mutant("bim_fmu_safe_damping_sign", BIM_FMU_C, ": -V(safe_damping)[i] * V(qd)[i];",
           ": V(safe_damping)[i] * V(qd)[i];", (BIM_SAFE,), "the safe mode pushes along qd"),
    Mutant("bim_fmu_clamp_one_sided", BIM_FMU_C, "V(tau)[i] = raw > lim ? lim : (raw < -lim ? -lim : raw);",
           "V(tau)[i] = raw > lim ? lim : raw;", (BIM_SAT,), "tau_max holds only the positive side"),
    # ---------------------------------------------------------------- relkin.c, paper B (1)-(2), Sec. IV
    Mutant("relkin_shift_sign", RELKIN_C, "out[n + j] -= c[1];", "out[n + j] += c[1];", (RELKIN,),
           "P's -S(w) with a lost sign in one row"),
    Mutant("relkin_rotate_transposed", RELKIN_C, "sign * (Ro[r] * in[(3 * b) * n + j] + Ro[3 + r]",
           "sign * (Ro[3 * r] * in[(3 * b) * n + j] + Ro[3 + r]", (RELKIN,), "R_A^-1 with one entry of R_A"),
    Mutant("relkin_jdot_cross_order", RELKIN_C,
           "cross(wo, col, c);\n            for (r = 0; r < 3; r++) a[(3 * b + r) * nA + j]",
           "cross(col, wo, c);\n            for (r = 0; r < 3; r++) a[(3 * b + r) * nA + j]", (RELKIN,),
           "d(R^T)/dt = +R^T S(wo) on arm A"),
    Mutant("relkin_jdot_pdot_sign", RELKIN_C, "for (r = 0; r < 3; r++) pbd[r * nB + j] -= c[r];",
           "for (r = 0; r < 3; r++) pbd[r * nB + j] += c[r];", (RELKIN,), "P' J_B with the wrong sign"),
    Mutant("relkin_frame_jdot_index", RELKIN_C, "for (r = 0; r < 3; r++) od[r] += c[r] * qd[j];",
           "for (r = 0; r < 3; r++) od[r] += c[r] * qd[i];", (RELKIN,), "o_i' with the wrong joint's rate"),
    Mutant("relkin_constraint_row", RELKIN_C, "Jh[j] = JR[2 * n + j];", "Jh[j] = JR[n + j];", (RELKIN,),
           "the normal row from J_R's y row"),
    Mutant("relkin_partition_sign", RELKIN_C, "B[i * m + k] = -Jh[i * n + idx1[k]];", "B[i * m + k] = Jh[i * n + idx1[k]];",
           (RELKIN,), "dOmega/dq1 = +(dh/dq2)^-1 dh/dq1"),
    Mutant("relkin_newton_sign", RELKIN_C, "for (k = 0; k < l; k++) q[idx2[k]] -= h[k];",
           "for (k = 0; k < l; k++) q[idx2[k]] += h[k];", (RELKIN,), "Newton climbs |h|"),
    Mutant("relkin_backsub_rhs", RELKIN_C, "s -= M[k * l + j] * b[j * nrhs + r];", "s -= M[k * l + j] * b[j * nrhs];",
           (RELKIN,), "back substitution reads the first right-hand side for all"),
    Mutant("relkin_pivot_smallest", RELKIN_C, "if (fabs(M[i * l + k]) > big) {", "if (fabs(M[i * l + k]) < big) {",
           (RELKIN_SOLVE,), "partial pivoting picks the smallest pivot"),
    # ---------------------------------------------------------------- exo_dual's pen-on-board contact
    Mutant("dual_depth_sign", DUAL_C, "e->depth = -e->k.x_co[2];", "e->depth = e->k.x_co[2];", (DUAL_LAW,),
           "penetration measured upwards"),
    Mutant("dual_through_the_board", DUAL_C, "e->depth > 0.0 && e->depth < V(board_thickness) && rho",
           "e->depth > 0.0 && rho", (DUAL_THICK,), "the board has no underside: a pen below it is still pushed"),
    Mutant("dual_fn_damping_sign", DUAL_C, "* e->depth - V(contact_damping) * e->xd_co[2])",
           "* e->depth + V(contact_damping) * e->xd_co[2])", (DUAL_LAW,), "the contact's damping pumps"),
    Mutant("dual_pen_torque_sign", DUAL_C, "+ JpL[r * NA + i] * e->f_pen[r];", "- JpL[r * NA + i] * e->f_pen[r];",
           (DUAL_HELD,), "the pen feels the board's reaction"),
    Mutant("dual_board_reaction_sign", DUAL_C, "- JpR[r * NB + i] * e->f_pen[r];", "+ JpR[r * NB + i] * e->f_pen[r];",
           (DUAL_HELD,), "the board is pushed like the pen"),
    Mutant("dual_force_frame", DUAL_C, "mat_vec(e->k.board_R, fb, e->f_pen);", "mat_t_vec(e->k.board_R, fb, e->f_pen);",
           (DUAL_HELD,), "the contact force rotated the wrong way into the world"),
    Mutant("dual_slip_frame", DUAL_C, "mat_t_vec(e->k.board_R, dv, e->xd_co);", "mat_vec(e->k.board_R, dv, e->xd_co);",
           (DUAL_HELD,), "the slip velocity rotated the wrong way into the board"),
    Mutant("dual_lambda_sign", DUAL_C, "V(lambda_n) = -e.fn;", "V(lambda_n) = e.fn;", (DUAL_LAW,),
           "lambda as the force on the pen"),
    Mutant("dual_stiffness_one_arm", DUAL_C, "omega = sqrt(V(contact_stiffness) * (inv_l + inv_r));",
           "omega = sqrt(V(contact_stiffness) * inv_l);", (DUAL_STIFF,),
           "the contact's frequency without the board's mobility"),
    # ---------------------------------------------------------------- human_hand's limb impedance, paper B (6), (12)-(19)
    Mutant("limb_rate_after_the_laps", HAND_C, "double rate = path_done(c, phase) ? 0.0 : TWO_PI",
           "double rate = TWO_PI", (LIMB_END,), "X_e stops but its velocity does not: the force stays after the laps"),
    Mutant("limb_damping_sign", HAND_C, "(V(xd_hand)[k] - xde[k])", "(V(xd_hand)[k] + xde[k])", (LIMB_EQ6,),
           "(6)'s damping on xd_hand + Xd_e"),
    Mutant("limb_phase_left_end", HAND_C, "intention_norm(c, t + 0.5 * h);", "intention_norm(c, t);", (LIMB_LAP,),
           "the phase by |F_d| at the sample's start, not its midpoint"),
    Mutant("limb_no_end_clamp", HAND_C, "if (V(path_laps) > 0 && S(path_phase) > end) S(path_phase) = end;",
           "if (V(path_laps) > 1 && S(path_phase) > end) S(path_phase) = end;", (LIMB_LAP,),
           "a single lap's last sample overshoots its end"),
    Mutant("limb_dk_unscaled", HAND_C, "(1.0 + V(stiffness_variation) * s / 3.0)", "(1.0 + V(stiffness_variation) * s)",
           (LIMB_DK,), "Delta K the sum of the sines, not their mean"),
    Mutant("limb_xe_ignores_target", HAND_C, "xe[k] = V(path_centre)[k] + V(t)[k] +", "xe[k] = V(path_centre)[k] +",
           (LIMB_MOVING,), "X_e does not follow the target input"),
    Mutant("limb_xde_ignores_target", HAND_C, "xde[k] = V(td)[k] + (k < 2", "xde[k] = (k < 2", (LIMB_MOVING,),
           "Xd_e without the target's velocity"),
    Mutant("limb_stiffness_sample_time", HAND_C, "stiffness_now(c, k, t) * (V(x_hand)[k] - xe[k])",
           "stiffness_now(c, k, t + h) * (V(x_hand)[k] - xe[k])", (LIMB_EQ6,),
           "the force with K + Delta K of the sample's end"),
    # ---------------------------------------------------------------- the glue's restore checks
    Mutant("glue_deserialize_unchecked", GLUE_C,
           "if (check_restored(c, bytes + sizeof h, \"fmi2DeSerializeFMUstate\") > fmi2Warning)",
           "if (0 && check_restored(c, bytes + sizeof h, \"fmi2DeSerializeFMUstate\") > fmi2Warning)", (TAMPERED,),
           "deserialized bytes taken unchecked"),
    Mutant("glue_set_state_unchecked", GLUE_C,
           "if (!snap || check_restored(c, &snap->core, \"fmi2SetFMUstate\") > fmi2Warning)",
           "if (!snap)", (FORGED,), "a state in memory set unchecked"),
    Mutant("glue_header_without_guid", GLUE_C,
           "h->size == sizeof(InstanceCore) &&\n           strncmp(h->guid, MODEL_GUID, sizeof h->guid) == 0;",
           "h->size == sizeof(InstanceCore);", (OTHER_FMU_STATE,), "another FMU's state of the same size taken"),
    Mutant("glue_offset_one_sided", GLUE_C, "(k->offset >= 0.0 && k->offset < h), \"offset\"",
           "(k->offset < h), \"offset\"", (TAMPERED,), "a continuous model's offset checked above the grid point only"),
    Mutant("glue_outputs_dirty_one_sided", GLUE_C, "k->outputs_dirty == 0 || k->outputs_dirty == 1",
           "k->outputs_dirty <= 1", (TAMPERED,), "a negative outputs_dirty taken"),
    Mutant("glue_bounds_one_sided", GLUE_C, "&& (x < vi->min || x > vi->max)) {", "&& (x > vi->max)) {",
           (STATE_BOUNDS,), "a restored parameter below its minimum taken"),
    Mutant("glue_time_passed_offset", GLUE_C, "st = fmu_state_require(t, k->ticks == 0 && k->offset == 0.0, \"state\", why);",
           "st = fmu_state_require(t, k->ticks == 0, \"state\", why);", (STATE_BEFORE_INIT,),
           "a state before initialization with an offset taken"),
    # ---------------------------------------------------------------- the scenario FMU and its stepper
    Mutant("stepper_jacobi_arms_swapped", STEPPER_C, "    if (jacobi) {\n", "    if (!jacobi) {\n", (MASTER_ALGO,),
           "Jacobi runs as Gauss-Seidel and Gauss-Seidel as Jacobi"),
    Mutant("stepper_step_time_late", STEPPER_C, "signals, (double)k * h, k, h, jacobi", "signals, (double)(k + 1) * h, k, h, jacobi",
           (MASTER_ALGO,), "each step named by its end time"),
    Mutant("system_init_ignores_inputs", SYSTEM_C, "rt->signals[k] = 0.0;\n    take_inputs(c);",
           "rt->signals[k] = 0.0;", (OPEN_INIT,), "inputs set in initialization mode unseen by the propagation"),
    Mutant("system_inputs_between_steps_unpropagated", SYSTEM_C,
           "if (take_inputs(c) && c->core.state == ST_STEP_COMPLETE) propagate(c);",
           "if (take_inputs(c) && c->core.state == ST_INIT_MODE) propagate(c);", (OPEN_BETWEEN,),
           "new inputs propagated in initialization mode only, not between steps"),
    Mutant("system_jacobi_ignored", SYSTEM_C, "h, SYS_JACOBI, &fail, NULL);", "h, 0, &fail, NULL);", (EXPORT_JACOBI,),
           "a Jacobi scenario exported as Gauss-Seidel"),
    # ---------------------------------------------------------------- the HIL core in C (hw_bridge/core, issue 28)
    # transport.c: python-can's udp_multicast msgpack map, both ways, and SocketCAN's struct can_frame
    Mutant("core_tr_fixint_past_127", TRANSPORT_C, "if (v < 0x80)\n        return put_byte(w, (uint8_t)v);",
           "if (v <= 0x80)\n        return put_byte(w, (uint8_t)v);", (HCB_BYTES, HCB_TO_PYTHON),
           "0x80 (SYNC's id) packed as a positive fixint: on the wire a fixmap"),
    Mutant("core_tr_uint8_as_uint16", TRANSPORT_C, "return put_be(w, 0xcc, v, 1);", "return put_be(w, 0xcd, v, 2);",
           (HCB_BYTES,), "ids 0x80-0xff in a uint16, not msgpack's smallest form that python-can's packer sends"),
    Mutant("core_tr_dlc_always_8", TRANSPORT_C, "put_key(&w, \"dlc\") || put_uint(&w, (uint32_t)len)",
           "put_key(&w, \"dlc\") || put_uint(&w, 8)", (HCB_TO_PYTHON,), "every frame's dlc 8, whatever its data"),
    Mutant("core_tr_extended_flag_dropped", TRANSPORT_C, "put_key(&w, \"is_extended_id\") || put_bool(&w, f->extended)",
           "put_key(&w, \"is_extended_id\") || put_bool(&w, 0)", (HCB_TO_PYTHON,), "29-bit ids sent as 11-bit frames"),
    Mutant("core_tr_error_flag_dropped", TRANSPORT_C, "put_key(&w, \"is_error_frame\") || put_bool(&w, f->error_frame)",
           "put_key(&w, \"is_error_frame\") || put_bool(&w, 0)", (HCB_TO_PYTHON,), "error frames sent as data frames"),
    Mutant("core_tr_uint_width_linear", TRANSPORT_C, "int bytes = 1 << (tag - 0xcc);", "int bytes = 1 + (tag - 0xcc);",
           (HCB_TO_CORE,), "a uint32 (a 29-bit id) read as 3 bytes"),
    Mutant("core_tr_11bit_id_bound", TRANSPORT_C, "(!f->extended && f->id > 0x7ff)", "(!f->extended && f->id >= 0x7ff)",
           (HCB_TO_CORE,), "the highest 11-bit id, 0x7FF, refused"),
    Mutant("core_tr_dlc_check_one_sided", TRANSPORT_C, "if (dlc >= 0 && dlc != f->len)", "if (dlc >= 0 && dlc < f->len)",
           (HCB_JUNK,), "a dlc above its data's length taken"),
    Mutant("core_tr_remote_frame_taken", TRANSPORT_C,
           "} else if (key_is(&k, \"is_remote_frame\") || key_is(&k, \"is_fd\")) {",
           "} else if (key_is(&k, \"is_fd\")) {", (HCB_JUNK,), "a remote frame taken as a data frame"),
    Mutant("core_tr_trailing_bytes_taken", TRANSPORT_C, "if (!have_id || r.p != r.end ||", "if (!have_id ||",
           (HCB_JUNK,), "a datagram with bytes past its map taken"),
    Mutant("core_tr_receipt_unstamped", TRANSPORT_C, "    frame->t = tr->rx_t;\n", "", (HCB_TO_CORE,),
           "a received frame without its receipt time"),
    Mutant("core_sock_eff_flag_dropped", TRANSPORT_C, "cf.can_id = (f->id & CAN_EFF_MASK) | CAN_EFF_FLAG;",
           "cf.can_id = f->id & CAN_EFF_MASK;", (HCB_SOCKETCAN,), "a 29-bit frame without CAN_EFF_FLAG"),
    Mutant("core_sock_err_flag_dropped", TRANSPORT_C, "cf.can_id = (f->id & CAN_ERR_MASK) | CAN_ERR_FLAG;",
           "cf.can_id = f->id & CAN_ERR_MASK;", (HCB_SOCKETCAN,), "an error frame without CAN_ERR_FLAG"),
    Mutant("core_sock_remote_taken", TRANSPORT_C, "if ((cf.can_id & CAN_RTR_FLAG) || cf.len > CAN_MAX_DLEN)",
           "if (cf.len > CAN_MAX_DLEN)", (HCB_SOCKETCAN_REFUSES,), "a remote frame unpacked as data"),
    Mutant("core_sock_len_bound", TRANSPORT_C, "if ((cf.can_id & CAN_RTR_FLAG) || cf.len > CAN_MAX_DLEN)",
           "if ((cf.can_id & CAN_RTR_FLAG) || cf.len >= CAN_MAX_DLEN)", (HCB_SOCKETCAN,), "an 8-byte frame refused"),
    Mutant("core_sock_short_buffer", TRANSPORT_C, "if (n < sizeof(struct can_frame) || f->len > CAN_MAX_DLEN)",
           "if (n + 1 < sizeof(struct can_frame) || f->len > CAN_MAX_DLEN)", (HCB_SOCKETCAN_REFUSES,),
           "a frame packed into a buffer one byte short"),
    # clock.c
    Mutant("core_clock_nanoseconds_as_micro", CLOCK_C, "1e-9 * (double)ts.tv_nsec", "1e-6 * (double)ts.tv_nsec",
           (CORE_CLOCK,), "tv_nsec read in the wrong unit"),
    Mutant("core_clock_realtime", CLOCK_C, "clock_gettime(CLOCK_MONOTONIC, &ts);", "clock_gettime(CLOCK_REALTIME, &ts);",
           (CORE_CLOCK,), "the wall clock, not perf_counter's"),
    # buscycle.c: echo filter, SYNC counter, heartbeats, the collect's deadline, wrong length, late frames, EMCY
    Mutant("core_bus_last_own_id_unfiltered", BUSCYCLE_C, "for (int i = 0; i < bus->layout.n_own; i++)",
           "for (int i = 0; i < bus->layout.n_own - 1; i++)", (HCB_ECHO,), "the highest own COB-ID's echo taken"),
    Mutant("core_bus_sync_counter_from_0", BUSCYCLE_C, "k % L->counter_max + 1 : 1", "k % L->counter_max : 1",
           (HCB_SYNC,), "the SYNC counter 0..max-1 (CiA 301: 1..max)"),
    Mutant("core_bus_status_every_sync_not_due", BUSCYCLE_C,
           "L->status_start[i] == 0 || L->status_start[i] == counter", "L->status_start[i] == counter",
           (ARM_ATTEMPTS,), "a drive whose status comes every SYNC (status_start 0) never due"),
    Mutant("core_bus_heartbeat_period_in_ms", BUSCYCLE_C, ">= L->heartbeat_period", ">= L->heartbeat_period * 1e-3",
           (HCB_HEARTBEAT,), "the bridge's heartbeat period taken for ms: a heartbeat every cycle"),
    Mutant("core_bus_heartbeat_after_failed_send", BUSCYCLE_C, "if (bus->rx.send_error == 0 && t_sync", "if (t_sync",
           (HCB_FAILED_SEND,), "the heartbeat sent after a SYNC or RPDO that failed"),
    Mutant("core_bus_past_deadline_reads_on", BUSCYCLE_C,
           "        if (current && hc_now() > deadline)\n            return;  /* as cycle.py's _pump", "        /* as",
           (HCB_PAST,), "a cycle collected after its deadline still takes the answers queued"),
    Mutant("core_bus_failed_sync_returns_before_run", BUSCYCLE_C, "if (!(bus->k >= 0 && bus->rx.sync < 0))",
           "if (!(bus->rx.sync < 0))", (HCB_INIT,), "an initializing cycle with a failed SYNC does not wait"),
    Mutant("core_bus_initializing_cycle_counted_missed", BUSCYCLE_C, "if (bus->rx.missed && bus->k >= 0)",
           "if (bus->rx.missed)", (HCB_INIT,), "cycles before the run counted as missed"),
    Mutant("core_bus_short_frame_taken", BUSCYCLE_C, "if (f->len != length) {", "if (f->len > length) {",
           (HCB_WRONG,), "a frame shorter than its PDO taken"),
    Mutant("core_bus_late_frames_read_as_current", BUSCYCLE_C, "receive(bus, -INFINITY, 0);",
           "receive(bus, -INFINITY, 1);", (HCB_LATE,), "the last cycle's late frames not dropped at the next SYNC"),
    Mutant("core_bus_emcy_code_big_endian", BUSCYCLE_C, "(uint16_t)(f->data[0] | f->data[1] << 8)",
           "(uint16_t)(f->data[0] << 8 | f->data[1])", (HCB_EMCY,), "the EMCY code read big-endian"),
    Mutant("core_bus_emcy_count_kept", BUSCYCLE_C, "    bus->n_emcy = 0;\n    *rx = bus->rx;", "    *rx = bus->rx;",
           (HCB_EMCY,), "EMCY frames reported again in every later cycle"),
    Mutant("core_bus_heartbeat_toggle_kept", BUSCYCLE_C, "f->data[0] & NMT_STATE_MASK", "f->data[0]",
           (HCB_HEARTBEATS,), "a heartbeat's toggle bit taken for its NMT state"),
    Mutant("core_bus_heartbeat_gap_reversed", BUSCYCLE_C, "f->t - s->drive_heartbeat_t[i] > s->drive_heartbeat_gap[i])",
           "f->t - s->drive_heartbeat_t[i] < s->drive_heartbeat_gap[i])", (HCB_HEARTBEATS,),
           "the longest heartbeat gap never grows"),
    Mutant("core_bus_motion_fields_swapped", BUSCYCLE_C,
           "rx->position[i] = le32(f->data);\n                rx->velocity[i] = le32(f->data + 4);",
           "rx->position[i] = le32(f->data + 4);\n                rx->velocity[i] = le32(f->data);", (HCB_MOTION,),
           "the motion TPDO's position and velocity swapped"),
    Mutant("core_bus_last_frame_time_kept", BUSCYCLE_C, "    bus->t_last = -INFINITY;\n    double t_sync",
           "    double t_sync", (HCB_COLLECT,), "a cycle that received nothing reports the last one's latency"),
    Mutant("core_bus_injected_errors_one_more", BUSCYCLE_C, "bus->k < bus->fail_first + bus->fail_cycles",
           "bus->k <= bus->fail_first + bus->fail_cycles", (ARM_PERMILLE,), "send_errors fails one cycle more"),
    # watchdogs.c: safety.py's bounds and order, the force frame's counter, the ring
    Mutant("core_wd_note_with_bound_1", WATCHDOGS_C, "if (n == 1 && bound > 1)", "if (n == 1)", (WD_CYCLES,),
           "a bound of one cycle notes and trips"),
    Mutant("core_wd_trips_every_cycle_past_bound", WATCHDOGS_C, "    if (n == bound)\n", "    if (n >= bound)\n",
           (WD_CYCLES,), "a bad run trips again every cycle past its bound"),
    Mutant("core_wd_run_not_reset", WATCHDOGS_C, "        wd->runs[run] = 0;\n        return;", "        return;",
           (WD_CYCLES,), "a good cycle does not end the bad run"),
    Mutant("core_wd_torque_limit_excluded", WATCHDOGS_C, "fabs(tau[i]) > s->max_torque[i]",
           "fabs(tau[i]) >= s->max_torque[i]", (WD_CYCLES,), "a torque of exactly the limit rejected"),
    Mutant("core_wd_nan_torque_passes", WATCHDOGS_C, "if (!isfinite(tau[i]) || fabs(", "if (fabs(", (WD_NONFINITE,),
           "a NaN torque command passes the gate"),
    Mutant("core_wd_violation_at_half", WATCHDOGS_C, "if (violation > 0.5)", "if (violation >= 0.5)", (WD_CYCLES,),
           "a violation flag of exactly 0.5 trips"),
    Mutant("core_wd_overrun_uncounted_after_trip", WATCHDOGS_C,
           "    count(wd, RUN_OVERRUN, !on_time, s->overrun_cycles, event(k, HC_EV_DEADLINE_OVERRUN, 0));\n"
           "    if (atomic_load_explicit(&wd->tripped, memory_order_relaxed))\n        return 0;",
           "    if (atomic_load_explicit(&wd->tripped, memory_order_relaxed))\n        return 0;\n"
           "    count(wd, RUN_OVERRUN, !on_time, s->overrun_cycles, event(k, HC_EV_DEADLINE_OVERRUN, 0));",
           (WD_CYCLES,), "overruns after a trip no longer counted (safety.py counts first)"),
    Mutant("core_wd_heartbeat_before_fault", WATCHDOGS_C,
           "        if (statusword[i] & FAULT_BIT) {\n            HcEvent ev = event(k, HC_EV_DRIVE_FAULT, i);\n"
           "            ev.code = statusword[i];\n            trip(wd, ev, 0);\n        }\n"
           "        heartbeat(wd, k, i, stats, now);\n",
           "        heartbeat(wd, k, i, stats, now);\n"
           "        if (statusword[i] & FAULT_BIT) {\n            HcEvent ev = event(k, HC_EV_DRIVE_FAULT, i);\n"
           "            ev.code = statusword[i];\n            trip(wd, ev, 0);\n        }\n", (WD_CYCLES,),
           "a drive's heartbeat checked before its fault bit: the first trip's reason not safety.py's"),
    Mutant("core_wd_heartbeat_timeout_inclusive", WATCHDOGS_C, "now - seen > wd->spec.heartbeat_timeout",
           "now - seen >= wd->spec.heartbeat_timeout", (WD_CYCLES,), "a heartbeat exactly the timeout old lost"),
    Mutant("core_wd_nmt_state_one_sided", WATCHDOGS_C, "drive_heartbeat_state[i] != NMT_OPERATIONAL) {",
           "drive_heartbeat_state[i] > NMT_OPERATIONAL) {", (WD_CYCLES,),
           "a drive stopped or initializing (state below 5) taken for operational"),
    Mutant("core_wd_emcy_reset_trips", WATCHDOGS_C, "rx->emcy_drive[e] == i && rx->emcy_code[e]",
           "rx->emcy_drive[e] == i", (WD_CYCLES,), "an EMCY error reset (code 0) trips"),
    Mutant("core_wd_emcy_overflow_inclusive", WATCHDOGS_C, "if (rx->n_emcy > HC_MAX_EMCY) {",
           "if (rx->n_emcy >= HC_MAX_EMCY) {", (WD_EMCY_KEPT,), "a cycle with exactly the EMCY kept taken for overflow"),
    Mutant("core_wd_force_limit_excluded", WATCHDOGS_C, "fabs(force[j]) <= s->max_force", "fabs(force[j]) < s->max_force",
           (WD_CYCLES,), "a force of exactly max_force implausible"),
    Mutant("core_wd_sensor_status_ignored", WATCHDOGS_C, "if (status || !plausible) {", "if (!plausible) {",
           (WD_CYCLES,), "the sensor's overload/fault status ignored"),
    Mutant("core_wd_counter_offset_c_remainder", WATCHDOGS_C, "return ((a % m) + m) % m;",
           "return a % m;", (WD_CYCLES, WD_LONG),
           "the counter's offset by C's remainder: negative across the 256 wrap"),
    Mutant("core_wd_resumed_offset_ignored", WATCHDOGS_C,
           "if (wd->has_resumed_offset && offset == wd->resumed_offset) {",
           "if (0) {", (WD_CYCLES, WD_LONG), "a sensor resumed on a new offset late forever"),
    Mutant("core_wd_failed_sync_not_late", WATCHDOGS_C, "int late = rx->sync < 0;", "int late = 0;",
           (WD_CYCLES, WD_LONG), "a force frame of a cycle whose SYNC failed checked against sync -1"),
    Mutant("core_wd_first_frame_stalled", WATCHDOGS_C, "int stalled = wd->has_last_counter && counter == wd->last_counter;",
           "int stalled = counter == wd->last_counter;", (WD_CYCLES, WD_LONG),
           "the first force frame with counter 0 taken for a stall"),
    Mutant("core_wd_send_error_bound", WATCHDOGS_C, "rx->send_error != 0, s->tpdo_missing_cycles, send",
           "rx->send_error != 0, s->sensor_missing_cycles, send", (WD_CYCLES,),
           "send errors counted against the sensor's bound"),
    Mutant("core_wd_ring_full_overwrites", WATCHDOGS_C, "if (head - tail >= HC_RING_EVENTS) {",
           "if (head - tail > HC_RING_EVENTS) {", (WD_RING_FULL,), "a full ring overwrites its oldest event"),
    Mutant("core_wd_ring_drop_uncounted", WATCHDOGS_C,
           "        atomic_fetch_add_explicit(&wd->dropped, 1, memory_order_relaxed);\n        return;",
           "        return;", (WD_RING_FULL,), "a full ring's drops not counted"),
    Mutant("core_wd_signal_sign_bit", WATCHDOGS_C, "(raw >> (s->length - 1)) & 1", "(raw >> s->length) & 1",
           (WD_DECODE,), "a signed signal's sign bit read one bit too high"),
    Mutant("core_wd_signal_fits_short", WATCHDOGS_C, "s->start_bit + s->length <= 64", "s->start_bit + s->length < 64",
           (WD_DECODE,), "a signal ending at the frame's last bit refused"),
    # pacer.c: rt.Pacer's miss and skip rules, the deadline, the SYNC offset
    Mutant("core_pacer_miss_in_seconds", PACER_C, "if (now - target > p->deadline * p->period) {",
           "if (now - target > p->deadline) {", (PACER_RULES,), "the deadline's fraction of a period read as seconds"),
    Mutant("core_pacer_lost_slots_burst", PACER_C,
           "        if (now - target > p->period) p->t0 = now - (double)k * p->period; /* skip the lost slots */\n", "",
           (PACER_RULES,), "a cycle a period late does not skip the lost slots: the next ones burst"),
    Mutant("core_pacer_every_miss_moves_t0", PACER_C, "if (now - target > p->period) p->t0 =", "p->t0 =",
           (PACER_RULES,), "a miss within the period moves t0 too"),
    Mutant("core_pacer_repeat_wait_on_time", PACER_C, "if (k == p->cycle) return p->last_miss != k;",
           "if (k == p->cycle) return 1;", (PACER_RULES,), "a later caller in a missed cycle told it is on time"),
    Mutant("core_pacer_t0_ignores_first_cycle", PACER_C, "p->t0 = now - (double)k * p->period, p->has_t0 = 1;",
           "p->t0 = now, p->has_t0 = 1;", (PACER_RULES,), "a run that starts at cycle k > 0 first waits k periods"),
    Mutant("core_pacer_deadline_offset_sign", PACER_C, "* p->period + offset;", "* p->period - offset;",
           (PACER_DEADLINE,), "a bus whose SYNC left late gets an earlier deadline, not a later one"),
    Mutant("core_pacer_deadline_at_cycle_end", PACER_C, "((double)k + p->deadline) * p->period",
           "((double)k + 1.0) * p->period", (PACER_DEADLINE,), "answers due at the cycle's end, not its deadline"),
    Mutant("core_pacer_synced_sign", PACER_C, "return t - p->first_sync_t;", "return p->first_sync_t - t;",
           (PACER_DEADLINE,), "a later SYNC's offset negative"),
    Mutant("core_pacer_first_sync_of_the_run", PACER_C, "if (p->first_sync_k != k) p->first_sync_k = k,",
           "if (p->first_sync_k < 0) p->first_sync_k = k,", (PACER_DEADLINE,),
           "offsets from the run's first SYNC, not each cycle's"),
    Mutant("core_pacer_unpaced_starts_unkept", PACER_C, "    if (!p->paced) {\n        keep_start(p, now);\n",
           "    if (!p->paced) {\n", (PACER_DEADLINE,), "an unpaced run reports no cycles"),
    # armslot.c: the torque gate, per-mille scaling (round half to even), the stop cycles, the outputs
    Mutant("core_arm_round_half_away", ARMSLOT_C, "(int16_t)nearbyint(tau[i] / arm->spec.rated_joint[i] * 1000.0)",
           "(int16_t)lround(tau[i] / arm->spec.rated_joint[i] * 1000.0)", (ARM_PERMILLE,),
           "per-mille rounded half away from zero, not half to even as Python's round"),
    Mutant("core_arm_permille_truncated", ARMSLOT_C, "(int16_t)nearbyint(tau[i] / arm->spec.rated_joint[i] * 1000.0)",
           "(int16_t)(tau[i] / arm->spec.rated_joint[i] * 1000.0)", (ARM_PERMILLE,), "per-mille truncated"),
    Mutant("core_arm_permille_first_joints_rating", ARMSLOT_C, "tau[i] / arm->spec.rated_joint[i] * 1000.0",
           "tau[i] / arm->spec.rated_joint[0] * 1000.0", (ARM_PERMILLE,), "every joint scaled by joint 1's rating"),
    Mutant("core_arm_torque_ungated", ARMSLOT_C,
           "permille[i] = torque ? (int16_t)nearbyint(tau[i] / arm->spec.rated_joint[i] * 1000.0) : 0;",
           "permille[i] = (int16_t)nearbyint(arm->in[i] / arm->spec.rated_joint[i] * 1000.0);", (ARM_PERMILLE,),
           "the input torque sent past the watchdogs' gate"),
    Mutant("core_arm_enabled_after_trip", ARMSLOT_C, "torque ? arm->spec.cw_enabled : arm->spec.cw_quick_stop",
           "arm->spec.cw_enabled", (ARM_PERMILLE,), "no quick stop controlword after a trip"),
    Mutant("core_arm_cycle_truncated", ARMSLOT_C, "long k = lround(t / h);", "long k = (long)(t / h);",
           (ARM_PERMILLE,), "the cycle number truncated: 0.003 / 0.001 is cycle 2"),
    Mutant("core_arm_set_real_bound", ARMSLOT_C, "if (vr[i] > (unsigned)arm->spec.n) return FMI_ERROR;",
           "if (vr[i] >= (unsigned)arm->spec.n) return FMI_ERROR;", (ARM_PERMILLE,), "the violation input refused"),
    Mutant("core_arm_velocity_first_joints_counts", ARMSLOT_C, "rx.velocity[i] / arm->spec.counts_per_rad[i]",
           "rx.velocity[i] / arm->spec.counts_per_rad[0]", (ARM_OUT,), "every joint's velocity by joint 1's encoder"),
    Mutant("core_arm_tau_applied_unrated", ARMSLOT_C, "rx.torque_actual[i] * arm->spec.rated_joint[i] / 1000.0",
           "rx.torque_actual[i] / 1000.0", (ARM_OUT,), "tau_applied in per-unit of the rated torque, not N.m"),
    Mutant("core_arm_status_by_motion_flag", ARMSLOT_C, "if (rx.status_ok[i]) {", "if (rx.motion_ok[i]) {",
           (ARM_OUT,), "tau_applied taken from a status that was not due"),
    Mutant("core_arm_fk_c12_sign", ARMSLOT_C, "c12 = c1 * c2 - s1 * s2", "c12 = c1 * c2 + s1 * s2", (ARM_OUT,),
           "cos(q1 + q2) with the wrong sign"),
    Mutant("core_arm_fk_elbow_index", ARMSLOT_C, "(x1 - elbow1) * arm->qd[1]", "(x1 - elbow2) * arm->qd[1]",
           (ARM_OUT,), "xd2's forearm lever with the elbow's other coordinate"),
    Mutant("core_arm_fk_xd1_sign", ARMSLOT_C, "x[2] = -x2 * arm->qd[0]", "x[2] = x2 * arm->qd[0]", (ARM_OUT,),
           "xd1's shoulder term with the wrong sign"),
    Mutant("core_arm_force_and_torque_swapped", ARMSLOT_C,
           "memcpy(arm->out + j, arm->f, (size_t)nf * sizeof(double));\n"
           "    memcpy(arm->out + j + nf, arm->tau_applied, (size_t)n * sizeof(double));",
           "memcpy(arm->out + j, arm->tau_applied, (size_t)n * sizeof(double));\n"
           "    memcpy(arm->out + j + n, arm->f, (size_t)nf * sizeof(double));", (ARM_OUT,),
           "tau_applied published before f_sensor"),
    Mutant("core_arm_get_real_bound", ARMSLOT_C, "if (vr[i] >= n_out) return FMI_ERROR;",
           "if (vr[i] > n_out) return FMI_ERROR;", (ARM_OUT,), "a value reference one past the outputs read"),
    Mutant("core_arm_missed_run_never_reset", ARMSLOT_C, "arm->missed_run = rx.missed ? arm->missed_run + 1 : 0;",
           "arm->missed_run += rx.missed;", (ARM_MISSED,), "the longest missed run counts every missed cycle"),
    Mutant("core_arm_stop_counts_failed_sends", ARMSLOT_C, "if (rx.send_error == 0) arm->stop_left--;",
           "arm->stop_left--;", (ARM_STOP,), "a stop cycle whose quick stop did not go out counted"),
    Mutant("core_arm_stop_attempts_inclusive", ARMSLOT_C, "arm->last_cycle - arm->stop_from < arm->spec.max_stop_attempts",
           "arm->last_cycle - arm->stop_from <= arm->spec.max_stop_attempts", (ARM_ATTEMPTS,),
           "one attempt more than max_stop_attempts"),
    Mutant("core_arm_stop_one_cycle_more", ARMSLOT_C, "due = arm->stop_left > 0 &&", "due = arm->stop_left >= 0 &&",
           (ARM_STOP,), "one stop cycle more than stop_cycles"),
    Mutant("core_arm_trip_noted_every_cycle", ARMSLOT_C, "if (!arm->stopping && hc_wd_tripped(arm->wd)) {",
           "if (hc_wd_tripped(arm->wd)) {", (ARM_STOP,), "the stop cycles restart in every cycle after the trip"),
    Mutant("core_arm_stop_from_next_cycle", ARMSLOT_C, "arm->stop_from = k;", "arm->stop_from = k + 1;", (ARM_STOP,),
           "the stop counted from the cycle after the trip's"),
    Mutant("core_arm_stop_request_unset", ARMSLOT_C, "if (!due) arm->stopped = 1, arm->stop_request = 1;",
           "if (!due) arm->stopped = 1;", (ARM_STOP,), "the loop is not told to end after the stop cycles"),
    Mutant("core_arm_steps_after_stop", ARMSLOT_C, "if (!arm->bus || arm->stopped) return FMI_ERROR;",
           "if (!arm->bus) return FMI_ERROR;", (ARM_STOP,), "a step after the stop is over sends again"),
    # ---------------------------------------------------------------- the simulated exoskeleton's cycle in C (issue 28)
    Mutant("core_dev_overload_bit_lost", DEVICE_C, "            status |= spec->overload;\n", "\n",
           (DEVICE_ENCODE,), "a saturated force frame without its overload bit"),
    Mutant("core_dev_saturation_at_full_scale", DEVICE_C, "if (fabs(f) > spec->full_scale) {",
           "if (fabs(f) >= spec->full_scale) {", (DEVICE_ENCODE,), "exactly full scale flagged as an overload"),
    Mutant("core_dev_rounding_away", DEVICE_C, "int64_t raw = (int64_t)nearbyint((value - s->offset) / s->scale);",
           "int64_t raw = (int64_t)round((value - s->offset) / s->scale);", (DEVICE_ENCODE,),
           "a count rounded half away from zero, not half to even (cantools: Python's round)"),
    Mutant("core_dev_offset_sign", DEVICE_C, "nearbyint((value - s->offset) / s->scale)",
           "nearbyint((value + s->offset) / s->scale)", (DEVICE_ODD,), "the DBC's offset added, not removed"),
    Mutant("core_dev_counter_modulus", DEVICE_C, "(double)(counter % 256)", "(double)(counter % 255)",
           (DEVICE_ENCODE,), "the 8-bit counter wrapped at 255"),
    Mutant("core_dev_signal_mask", DEVICE_C, "(((uint64_t)1 << s->length) - 1)", "(((uint64_t)1 << s->length))",
           (DEVICE_ODD,), "a negative count spills past its signal's bits"),
    Mutant("core_dev_right_length_ignored", DEVICE_C, "if (f->len == p->length) {", "if (f->len != p->length) {",
           (DEVICE_RUN,), "the length check inverted: every command ignored"),
    Mutant("core_dev_target_unsigned", DEVICE_C, "st->target[i] = (int32_t)get_le(f->data + offset, p->size[e], 1);",
           "st->target[i] = (int32_t)get_le(f->data + offset, p->size[e], 0);", (DEVICE_RUN,),
           "a negative torque command read as a large positive one"),
    Mutant("core_dev_torque_units", DEVICE_C, "/ 1e6 * spec->gear[i];", "/ 1e3 * spec->gear[i];", (DEVICE_RUN,),
           "per-mille of the rated torque in mN.m taken as N.m"),
    Mutant("core_dev_status_pdo_every_sync", DEVICE_C, "if (pdo->trans > 1 && (counter - pdo->start) % pdo->trans)",
           "if (pdo->trans > 1 && counter % pdo->trans)", (DEVICE_RUN,),
           "a status TPDO's SYNC start value ignored"),
    Mutant("core_dev_velocity_from_q", DEVICE_C,
           "counts(ph->signals[ph->qd_index[drive]], spec->counts_per_rad[drive], &c);",
           "counts(ph->signals[ph->q_index[drive]], spec->counts_per_rad[drive], &c);", (DEVICE_RUN,),
           "the velocity TPDO carries the position"),
    Mutant("core_dev_fault_cycle_late", DEVICE_C, "if (st->cycle >= spec->python_cycle", "if (st->cycle > spec->python_cycle",
           (DEVICE_FAULT,), "the cycle a planned fault acts in served in C: the fault one cycle late"),
    Mutant("core_dev_heartbeat_not_kept", DEVICE_C, "st->master_heartbeat_t = hc_now();", "(void)0;", (DEVICE_RUN,),
           "the bridge's heartbeats heard in C not kept: the drives' consumers fire mid-run"),
    Mutant("core_dev_steady_command_not_checked", DEVICE_C,
           "&& get_le(f->data + offset, p->size[e], 0) != (int64_t)spec->controlword[i])",
           "&& 0)", (DEVICE_RUN,), "the quick stop's controlword taken as a command in C: the drives never stop"),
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
               PYTHONDONTWRITEBYTECODE="1", EXO_COSIM_MUTANTS="1")  # tests/conftest.py: no shrinking
    return env


def build(scratch: Path) -> tuple[bool, str]:
    v = venv()
    # -o: never remake the venv stamp from the scratch copy (that would reinstall the package from it)
    cmd = ["make", "-s", "-C", str(scratch), f"VENV={v}", "-o", f"{v}/.installed", "fmus", "testlibs"]
    proc = subprocess.run(cmd, env=env_for(scratch), capture_output=True, text=True)
    return proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]


def run_tests(scratch: Path, tests, timeout: float) -> tuple[str, str, float]:
    """('pass' | 'fail' | 'error' | 'timeout', first failing test or note, seconds). 'error': a
    test's set-up failed, not the test (a mutant of a source a fixture compiles, such as the
    scenario FMU's, that does not compile shows so): reported apart, to be looked at."""
    cmd = [str(venv() / "bin" / "python"), "-m", "pytest", "-x", "-q", "-rfE", "-p", "no:cacheprovider",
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
    failed = re.findall(r"^(FAILED|ERROR) (\S+)", out, re.M)
    if failed:
        return ("fail" if failed[0][0] == "FAILED" else "error"), failed[0][1], seconds
    return "fail", out.strip().splitlines()[-1] if out.strip() else f"rc {proc.returncode}", seconds  # a crash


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
            row.update(status={"pass": "SURVIVED", "fail": "killed", "error": "killed (set-up error)",
                               "timeout": "killed (timeout)"}[result], by=note)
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
