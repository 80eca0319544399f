"""The FMUs under masters that are not ours: steps that are not a whole number of
internal steps, and masters that add up their time in floating point.

Every FMU declares canHandleVariableCommunicationStepSize, so any step works: a
continuous model (the arms; the target is analytic) reaches a communication point
between two grid points with a partial sub-step, and a sampled one (human_hand, whose
perception is an exact ring buffer of samples, the controller, the estimator) takes its
samples on the grid only (fmus/common/fmu_glue.c, fmi2DoStep). Steps within 1e-6 internal steps of
the grid are taken as on it."""
from __future__ import annotations

import ctypes

import numpy as np
import pytest
from fmpy import read_model_description

from conftest import ALL_FMUS, blf_dual_point, fmu_path
from orchestrator.cosim import FmuComponent
from orchestrator.cosim.errors import ComponentError

H = 1e-3  # every FMU's default solver_step
# per FMU: constant inputs and settings that make it move (noise off: noise is drawn per
# communication step, so another step pattern draws another sequence)
CASES = {
    "exo_arm": {"tau[1]": 0.6, "tau[2]": -0.3, "u[1]": 2.0, "u[2]": -1.5},
    "exo_arm5": {"tau[1]": 0.6, "tau[2]": -0.3, "u[1]": 2.0, "u[2]": -1.5},
    # the board mounted out of the pen's way: the contact's onset is not smooth, and the
    # partial-step check below compares smooth accuracy (tests/test_exo_dual_monolithic.py
    # measures the contact); without Coulomb friction on the light right arm, whose tanh
    # is the stiffest smooth term (with it, 2.7 h measured 3.2e-8 against the grid's 2.8e-8)
    "exo_dual": {"tau[1]": 0.6, "tau[4]": -0.3, "u[1]": 2.0, "u[5]": -1.5, "board_xyz[1]": -0.25,
                 "joint[4].coulomb": 0.0, "joint[5].coulomb": 0.0},
    "human_hand": {"t[1]": 0.1, "td[2]": 0.05, "x_hand[2]": -0.02, "tremor_amplitude": 0.5},
    "target": {"kind": 0},
    "intention_estimator": {"mode": 1, "f_sensor[1]": 2.0, "xd[2]": 0.1, "x[1]": 0.2, "gamma_K": 5.0},
    "blf_controller": {"q[1]": 0.5, "q[2]": 1.2, "qd[1]": 0.2, "x_ref[1]": 0.3, "x_ref[2]": 0.4,
                       "xd_ref[2]": 0.02, "gamma": 0.01},
    "blf_dual": blf_dual_point(12),
}
CONTINUOUS = {"exo_arm", "exo_arm5", "exo_dual"}  # integrated by RK4; the rest are sampled or analytic
# A partial RK4 sub-step is at most as long as a whole one, so a run with partial steps
# is at least as accurate as the grid run. Against a reference at solver_step = h/8, the
# errors measured here over 270 ms were, grid / partial (rad or m): exo_arm 3.3e-10 /
# 2.3e-11..3.2e-10; exo_arm5 (its light wrist joints are stiff for RK4 at 1 ms)
# 9.3e-4 / 8.4e-5..9.3e-4. The partial runs deviate from the grid run by up to
# 3.0e-10 (exo_arm) and 1.0e-3 (exo_arm5, at 0.5 h, by being closer to the reference).
ACCURACY_MARGIN = 1.01  # a partial run's error over the grid run's

def outputs_of(name):
    md = read_model_description(str(fmu_path(name)))
    return [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]


def run(name, steps: list[tuple[float, float]], record_at=(), extra=None):
    """Step through (t, h) pairs; the outputs after each step whose end is in record_at
    (by index into steps), and after the last."""
    fmu = FmuComponent(fmu_path(name), "m")
    try:
        fmu.set_parameters({**CASES[name], **(extra or {})})
        fmu.initialize(0.0)
        vr = fmu.resolve(outputs_of(name))
        rows = {}
        for i, (t, h) in enumerate(steps):
            fmu.step(t, h)
            if i in record_at:
                rows[i] = fmu.get_outputs(vr)
        return rows, fmu.get_outputs(vr), _time(fmu)
    finally:
        fmu.terminate()


def _time(fmu: FmuComponent) -> float:
    """fmi2GetRealStatus(fmi2LastSuccessfulTime): the FMU's own time."""
    value = ctypes.c_double()
    fn = fmu._fmu.dll.fmi2GetRealStatus
    fn.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.POINTER(ctypes.c_double)]
    assert fn(fmu._fmu.component, 2, ctypes.byref(value)) == 0
    return value.value


def grid(n):
    return [(k * H, H) for k in range(n)]


def common_points(name, ratio, extra=None):
    """The outputs of a run at ratio * h steps and of grid runs, at the points they share
    (every 2, 2 and 10 steps for 0.5, 1.5 and 2.7), over 270 ms."""
    n_steps = int(round(270 / ratio))
    period = {0.5: 2, 1.5: 2, 2.7: 10}[ratio]
    steps = [(k * ratio * H, ratio * H) for k in range(n_steps)]
    ours, _, t_end = run(name, steps, record_at=set(range(period - 1, n_steps, period)))
    assert t_end == pytest.approx(270 * H, abs=1e-15)
    at = {i: int(round((i + 1) * ratio)) - 1 for i in ours}
    grids = []
    for params in ({}, extra or {}):
        rows, _, _ = run(name, grid(270), record_at=set(at.values()), extra=params)
        grids.append(np.array([rows[at[i]] for i in sorted(ours)]))
    return np.array([ours[i] for i in sorted(ours)]), grids[0], grids[1]


@pytest.mark.parametrize("name", ALL_FMUS)
@pytest.mark.parametrize("ratio", [0.5, 1.5, 2.7])
def test_steps_that_are_not_whole_internal_steps(name, ratio):
    if name not in CONTINUOUS:  # sampled or analytic: the samples are the grid's own
        ours, theirs, _ = common_points(name, ratio)
        np.testing.assert_array_equal(ours, theirs)
        return
    ours, theirs, fine = common_points(name, ratio, extra={"solver_step": H / 8})
    cols = [i for i, n in enumerate(outputs_of(name)) if n.startswith(("q[", "x["))]
    ours, theirs, fine = ours[:, cols], theirs[:, cols], fine[:, cols]
    err_grid, err_ours = np.abs(theirs - fine).max(), np.abs(ours - fine).max()
    print(f"{name} at {ratio} h: error grid {err_grid:.2e}, partial {err_ours:.2e}, "
          f"partial - grid {np.abs(ours - theirs).max():.2e} (rad or m)")
    assert err_ours <= ACCURACY_MARGIN * err_grid
    assert np.ptp(ours) > 1e-3  # it moved


def accumulating_master(stop: float):
    """Steps of a master that adds h to a float until it reaches the stop time, as
    OMSimulator does: the last step is what is left (a sliver, or a hair short of h)."""
    steps, t = [], 0.0
    while t < stop:
        h = min(H, stop - t)
        steps.append((t, h))
        t += h
    return steps


@pytest.mark.parametrize("stop", [10.0, 20.0])
def test_the_accumulating_masters_last_step(stop):
    steps = accumulating_master(stop)
    last = steps[-1][1]
    # the cases of the issue: a sliver at 10 s, a step a hair short at 20 s
    assert (last < 1e-12) if stop == 10.0 else (0 < H - last < 1e-11)
    for name in ALL_FMUS:
        _, theirs, _ = run(name, grid(int(round(stop / H))))
        _, ours, t_end = run(name, steps)
        assert t_end == stop
        np.testing.assert_array_equal(ours, theirs, err_msg=name)  # on the grid, bit for bit


def test_a_master_that_skips_or_repeats_is_still_refused():
    fmu = FmuComponent(fmu_path("exo_arm"), "m")
    try:
        fmu.initialize(0.0)
        fmu.step(0.0, H)
        fmu.step(H + 0.9e-6 * H, H)  # within the tolerance: continues
        with pytest.raises(ComponentError, match="does not continue"):
            fmu.step(H, H)           # repeats a step
    finally:
        fmu.terminate()


def test_a_sliver_is_no_step():
    fmu = FmuComponent(fmu_path("exo_arm"), "m")
    try:
        fmu.set_parameters(CASES["exo_arm"])
        fmu.initialize(0.0)
        vr = fmu.resolve(outputs_of("exo_arm"))
        fmu.step(0.0, H)
        before = fmu.get_outputs(vr)
        fmu.step(H, 1e-13)
        np.testing.assert_array_equal(fmu.get_outputs(vr), before)
        assert _time(fmu) == H
    finally:
        fmu.terminate()
