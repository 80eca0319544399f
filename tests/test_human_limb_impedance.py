"""human_hand's limb-impedance mode (paper B eq. (6)): the muscle force is -F_m of the
impedance around X_e(t), sampled like the tracking law; X_e runs the circle with the
subject's own timing and stops after its laps, at paper B's completion times; Delta K(t)
is seeded and bounded; bad parameters and inputs are refused as in the tracking mode."""
import math
import subprocess
import tomllib

import numpy as np
import pytest
from scipy.integrate import quad

from conftest import BUILD, ROOT, fmu_path
from orchestrator.cosim import FmuComponent
from orchestrator.cosim.errors import ComponentError

H = 1e-3
SUBJECTS = ROOT / "scenarios" / "subjects_paperB.toml"
OUT = ["u[1]", "u[2]", "intention[1]", "intention[2]", "stiffness[1]", "stiffness[2]", "F_d[1]", "F_d[2]"]
LIMB = {"mode": 1, "path_centre[1]": 0.4, "path_centre[2]": 0.1, "seed": 7}


def subjects():
    with open(SUBJECTS, "rb") as f:
        return tomllib.load(f)["subjects"]


def params_of(table: dict) -> dict:
    out = {}
    for k, v in table.items():
        if isinstance(v, list):
            out.update({f"{k}[{i + 1}]": x for i, x in enumerate(v)})
        else:
            out[k] = v
    return out


def make(params):
    fmu = FmuComponent(fmu_path("human_hand"), "human")
    fmu.set_parameters(params)
    fmu.initialize(0.0)
    return fmu


def eq6_worst(target=None) -> float:
    """u after the sample from t_k against -(B (xd_k - Xd_e(t_k)) + (K + dK(t_k)) (x_k - X_e(t_k))),
    with X_e(t_k), K + dK(t_k) the FMU's own outputs at t_k, X_e checked to lie on the
    circle about path_centre + the target input, and Xd_e = the target's velocity + the
    documented phase rate; target(t) gives the inputs t and td (None: at rest at 0)."""
    p = {**LIMB, "limb_damping[1]": 11.0, "limb_damping[2]": 9.0, "path_lap_time": 7.0, "path_laps": 0}
    fmu = make(p)
    inp = fmu.resolve(["x_hand[1]", "x_hand[2]", "xd_hand[1]", "xd_hand[2]"])
    target_in = fmu.resolve(["t[1]", "t[2]", "td[1]", "td[2]"])
    out = fmu.resolve(OUT)
    B, r, T, c = np.array([11.0, 9.0]), 0.05, 7.0, np.array([0.4, 0.1])
    rng = np.random.default_rng(1)
    worst = 0.0
    tt, td = (np.zeros(2), np.zeros(2)) if target is None else target(0.0)
    fmu.set_inputs(target_in, [*tt, *td])
    y = fmu.get_outputs(out)
    for k in range(3000):
        t = k * H
        x = c + tt + np.array([0.05, 0.0]) + 0.01 * np.array([math.sin(2 * t), math.cos(3 * t)]) + \
            1e-3 * rng.normal(size=2)
        xd = td + 0.05 * rng.normal(size=2)
        fmu.set_inputs(inp, [*x, *xd])
        xe, K, fd = y[2:4], y[4:6], y[6:8]
        assert np.hypot(*(xe - c - tt)) == pytest.approx(r, abs=1e-12)  # on the circle about centre + target
        phase = math.atan2(*(xe - c - tt)[::-1])
        xde = td + r * 2 * math.pi / T * np.hypot(*fd) * np.array([-math.sin(phase), math.cos(phase)])
        want = -(B * (xd - xde) + K * (x - xe))
        fmu.step(t, H)
        if target is not None:  # the target moves between samples, as a target FMU's outputs do
            tt, td = target(t + H)
            fmu.set_inputs(target_in, [*tt, *td])
        y = fmu.get_outputs(out)
        worst = max(worst, np.max(np.abs(y[:2] - want)))
    fmu.terminate()
    return worst


def test_the_force_is_paper_b_eq_6_of_the_sampled_hand():
    """Eq. (6) sampled, the target at rest: the law to rounding, whatever the hand does."""
    worst = eq6_worst()
    print(f"eq. (6) sampled: worst deviation {worst:.1e} N")
    assert worst < 1e-9


def test_the_force_is_eq_6_about_a_moving_target_with_a_varying_stiffness():
    """The circle rides on the target input, X_e = path_centre + t + r (cos, sin), and
    Xd_e adds its velocity td (the test above holds the target at 0, where neither term
    shows); K + Delta K varies (stiffness_variation = 0.2 by default)."""
    def target(t):
        return (np.array([0.03 * math.sin(1.3 * t), -0.02 * math.cos(0.7 * t)]),
                np.array([0.039 * math.cos(1.3 * t), 0.014 * math.sin(0.7 * t)]))
    worst = eq6_worst(target)
    print(f"eq. (6) about a moving target: worst deviation {worst:.1e} N")
    assert worst < 1e-9


def test_after_the_laps_x_e_stands_still_and_the_force_on_it_vanishes():
    """A hand that stays on X_e, still: while X_e runs the circle the limb pulls it along
    with u = B Xd_e, |Xd_e| = r (2 pi / T) |F_d|; once the laps are done X_e stops, and so
    must its velocity in eq. (6): u = 0, not B times the speed it had (the lap test checks
    where X_e stops, not that it stopped moving)."""
    s = subjects()["subject1"]
    left = params_of(s["human_left"])
    fmu = make(left)
    inp = fmu.resolve(["x_hand[1]", "x_hand[2]", "xd_hand[1]", "xd_hand[2]"])
    out = fmu.resolve(["u[1]", "u[2]", "intention[1]", "intention[2]", "F_d[1]", "F_d[2]"])
    B = np.array([left["limb_damping[1]"], left["limb_damping[2]"]])
    r, T = left["path_radius"], left["path_lap_time"]
    y = fmu.get_outputs(out)
    moving, still = [], []
    for k in range(int(round((s["completion_time"] + 0.5) / H))):
        xe, fd = y[2:4], y[4:6]
        fmu.set_inputs(inp, [*xe, 0.0, 0.0])
        fmu.step(k * H, H)
        y = fmu.get_outputs(out)
        (still if np.array_equal(y[2:4], xe) else moving).append((k, np.abs(y[:2] / B), r * 2 * math.pi / T *
                                                                  np.hypot(*fd)))
    fmu.terminate()
    # while moving: |u / B| is the speed of X_e at the sample's start, to rounding
    for k, speed, want in moving:
        assert np.hypot(*speed) == pytest.approx(want, rel=1e-12), k
    assert moving and still and moving[-1][0] < still[0][0]  # it ran, then stopped for good
    assert all(b[0] == a[0] + 1 for a, b in zip(still, still[1:]))
    print(f"X_e stopped at step {still[0][0]}; |u| after: {max(np.hypot(*v) for _, v, _ in still):.1e} N / B")
    assert all(np.hypot(*v) < 1e-12 for _, v, _ in still[1:])


@pytest.mark.parametrize("name", ["subject1", "subject3", "subject5"])
def test_the_lap_takes_paper_b_completion_time(name):
    """X_e's phase is (2 pi / T) integral |F_d| dt (to the midpoint rule's 1e-9 rad), and the
    lap ends, X_e back at its start and still, at Fig. 10's completion time."""
    s = subjects()[name]
    left = params_of(s["human_left"])
    fmu = make(left)
    out = fmu.resolve(["intention[1]", "intention[2]"])
    c = np.array([left["path_centre[1]"], left["path_centre[2]"]])
    T, phi0 = left["path_lap_time"], left["path_phase0"]
    fd = lambda t: math.hypot(left["fd_a[1]"] + left["fd_b[1]"] * t, left["fd_a[2]"] + left["fd_b[2]"] * t)
    worst, unwrapped, last, done_at = 0.0, phi0, phi0, None
    start = fmu.get_outputs(out)
    for k in range(int(round((s["completion_time"] + 0.5) / H))):
        fmu.step(k * H, H)
        xe = fmu.get_outputs(out)
        a = math.atan2(xe[1] - c[1], xe[0] - c[0])
        unwrapped += (a - last + math.pi) % (2 * math.pi) - math.pi
        last = a
        t = (k + 1) * H
        if done_at is None:
            want = phi0 + 2 * math.pi / T * quad(fd, 0.0, t)[0]
            if want >= phi0 + 2 * math.pi:
                done_at = t
            else:
                worst = max(worst, abs(unwrapped - want))
    end = fmu.get_outputs(out)
    fmu.terminate()
    print(f"{name}: lap done at {done_at:.3f} s (paper B: {s['completion_time']} s), phase error {worst:.1e} rad")
    assert worst < 1e-9
    assert abs(done_at - s["completion_time"]) < 2e-3
    np.testing.assert_allclose(end, start, atol=1e-12)


def test_the_variable_stiffness_is_seeded_and_bounded():
    def trace(seed, variation=0.2):
        fmu = make({**LIMB, "seed": seed, "stiffness_variation": variation})
        out = fmu.resolve(["stiffness[1]", "stiffness[2]"])
        rows = []
        for k in range(20000):
            fmu.step(k * H, H)
            rows.append(fmu.get_outputs(out))
        fmu.terminate()
        return np.array(rows)
    a, b, c = trace(7), trace(7), trace(8)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    K = np.array([350.0, 280.0])
    dk = a / K - 1.0
    assert np.all(np.abs(dk) <= 0.2 + 1e-12) and np.ptp(dk) > 0.15  # it varies, within +-20 %
    np.testing.assert_array_equal(trace(7, 0.0), np.tile(K, (20000, 1)))


def test_the_tracking_mode_is_unchanged_by_the_new_parameters():
    """Mode 0 ignores every limb-impedance parameter (bit for bit), and reports no stiffness."""
    def run(extra):
        fmu = make({"t[1]": 0.1, "td[2]": 0.05, "motor_noise": 0.1, "tremor_amplitude": 0.3, **extra})
        out = fmu.resolve(OUT)
        rows = []
        for k in range(500):
            fmu.step(k * H, H)
            rows.append(fmu.get_outputs(out))
        fmu.terminate()
        return np.array(rows)
    base = run({})
    np.testing.assert_array_equal(base, run({"limb_stiffness[1]": 900.0, "path_radius": 0.2, "fd_a[1]": 3.0,
                                             "stiffness_variation": 0.5, "path_lap_time": 2.0}))
    assert np.all(base[:, 4:] == 0.0)


@pytest.mark.parametrize("mode", [0, 1])
def test_a_non_finite_input_is_refused_in_both_modes(mode):
    fmu = make({**LIMB, "mode": mode})
    vr = fmu.resolve(["x_hand[1]"])
    with pytest.raises(ComponentError):
        fmu.set_inputs(vr, [math.nan])
    fmu.terminate()


BAD = ["mode=2",
       "mode=1,limb_stiffness[1]=0@limb_stiffness[1]",
       "mode=1,path_lap_time=0@path_lap_time",
       "limb_damping[2]=-1",
       "stiffness_variation=0.95",
       "stiffness_variation_frequency=-1",
       "path_radius=-0.01",
       "path_laps=-1"]


def test_bad_limb_parameters_are_refused_under_sanitizers():
    binary = BUILD / "ctest" / "human_hand_misuse"
    if not binary.exists():
        pytest.fail(f"{binary} is missing: run `make ctests`")
    proc = subprocess.run([str(binary), *BAD], capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert "Sanitizer" not in out and "runtime error" not in out, out[-4000:]
    failures = [line for line in proc.stdout.splitlines() if line.startswith("not ok")]
    assert proc.returncode == 0 and not failures, "\n".join(failures)
    for case in BAD:
        assert f"bad parameter {case} is refused" in proc.stdout, case
