"""The human_hand FMU: exact visual delay, the LQR design, impairments, seeded noise,
state round trips, and the closed loop with the exo_arm FMU."""
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from conftest import ROOT, fmu_path
from orchestrator.cosim import FmuComponent

STEP = 1e-3
sys.path.insert(0, str(ROOT / "tools"))
import design_human_gains  # noqa: E402

TARGET = ["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"]
HAND = ["x_hand[1]", "x_hand[2]", "xd_hand[1]", "xd_hand[2]"]


def human(**params):
    fmu = FmuComponent(fmu_path("human_hand"), "human")
    fmu.set_parameters(params)
    fmu.initialize(0.0)
    return fmu


# 0.143 / 0.001 and 0.059 / 0.001 fall just below a whole number in floating point: the
# delay in samples must be rounded, not truncated
@pytest.mark.parametrize("delay, prediction", [(0.12, False), (0.12, True), (0.037, False), (0.0, False),
                                               (0.143, False), (0.059, True)])
def test_a_target_step_is_seen_exactly_one_delay_later(delay, prediction):
    fmu = human(visual_delay=delay, prediction=prediction)
    t_in, seen = fmu.resolve(["t[1]"]), fmu.resolve(["t_perceived[1]"])
    step_at, first_seen = 100, None
    for k in range(400):
        fmu.set_inputs(t_in, [0.05 if k >= step_at else 0.0])
        fmu.step(k * STEP, STEP)
        if first_seen is None and fmu.get_outputs(seen)[0] == 0.05:
            first_seen = k + 1  # outputs after this step belong to time index k + 1
    fmu.terminate()
    delay_samples = round(delay / STEP)
    # zero delay shows the latest input, which reaches the outputs at the next point
    assert first_seen == step_at + max(delay_samples, 1)


def test_prediction_extrapolates_over_the_delay():
    """A target moving at constant velocity: the intention leads what is seen by v * D."""
    fmu = human(visual_delay=0.1, prediction=True)
    h_in = fmu.resolve(["t[1]", "td[1]"])
    out = fmu.resolve(["t_perceived[1]", "intention[1]"])
    for k in range(300):
        t = k * STEP
        fmu.set_inputs(h_in, [0.2 * t, 0.2])
        fmu.step(t, STEP)
    seen, intention = fmu.get_outputs(out)
    t_now = 300 * STEP
    assert seen == pytest.approx(0.2 * (t_now - 0.1), abs=1e-15)  # rounding: measured 7e-18
    assert intention == pytest.approx(0.2 * t_now, abs=1e-15)  # measured 1.4e-17
    fmu.terminate()


# The spread of the Riccati solve, measured on this machine kind over four library sets
# (numpy 1.26-2.4, scipy 1.11-1.17, python-control 0.10.0-0.10.2) and five OpenBLAS kernels
# (OPENBLAS_CORETYPE; docs/setup.md): at most 4.8e-15 relative from the analytic Butterworth
# gains. The bound keeps a factor of 10 on it; the table's 12-digit rounding is exact while
# the solve is within 5e-13.
LQR_SPREAD_RTOL = 5e-14


@pytest.mark.parametrize("subject", [{}, {"mass": 3.1, "strength": 0.55, "delay": 0.17},
                                     {"mass": 5.7, "strength": 0.8, "delay": 0.10}])
def test_the_lqr_solve_is_the_analytic_butterworth_design_within_the_libraries_spread(subject):
    """A triple integrator under Q = diag(w^6, 0, 0), R = 1 has the unit-input gains
    [w^3, 2 w^2, 2 w] (Butterworth, radius w); the FMU's K_p, K_v are those over the strength."""
    from orchestrator.experiments import gains
    w = gains.pole_radius(**subject)
    s = subject.get("strength", gains.reference()["strength"])
    analytic = np.array([w**3 / s, 2 * w**2 / s, 2 * w])
    np.testing.assert_allclose(gains.unrounded_design(**subject)[0], analytic, rtol=LQR_SPREAD_RTOL, atol=0)
    np.testing.assert_allclose(gains.design(**subject)[0], analytic, rtol=10.0 ** -(gains.DESIGN_DIGITS - 1), atol=0)


def test_gain_table_is_the_lqr_design():
    """The table's K comes from the script (reproducible), and the design's poles
    are the Butterworth pattern of radius omega, all stable."""
    assert subprocess.run([sys.executable, str(ROOT / "tools" / "design_human_gains.py"), "--check"]).returncode == 0
    K, poles = design_human_gains.design()
    omega = design_human_gains.OMEGA
    expected = np.array([-omega, omega * (-0.5 + 1j * np.sqrt(3) / 2), omega * (-0.5 - 1j * np.sqrt(3) / 2)])
    assert np.all(poles.real < 0)
    np.testing.assert_allclose(np.sort_complex(poles), np.sort_complex(expected), rtol=1e-9)
    A, B = design_human_gains.error_dynamics()
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(A - B @ K[None, :])), np.sort_complex(expected),
                               rtol=1e-9)


def test_fmu_closed_loop_on_the_design_plant_has_the_design_poles():
    """The FMU's law driving the design plant (a point mass of design_mass, integrated
    exactly over each sample), without delay or noise: the identified discrete poles
    are exp(lambda h) of the LQR design."""
    m = 4.0
    fmu = human(visual_delay=0.0, design_mass=m, prediction=False)
    hand_in, u_out = fmu.resolve(["x_hand[1]", "xd_hand[1]"]), fmu.resolve(["u[1]"])
    x, v, xs = 0.01, 0.0, []
    for k in range(600):
        fmu.set_inputs(hand_in, [x, v])
        u = fmu.get_outputs(u_out)[0]
        fmu.step(k * STEP, STEP)
        x, v = x + v * STEP + u * STEP**2 / (2 * m), v + u * STEP / m
        xs.append(x)
    fmu.terminate()
    xs = np.array(xs)
    # a third-order LTI output obeys x[k+3] = a1 x[k+2] + a2 x[k+1] + a3 x[k]
    rows = np.column_stack([xs[2:-1], xs[1:-2], xs[:-3]])
    a = np.linalg.lstsq(rows, xs[3:], rcond=None)[0]
    identified = np.roots([1.0, -a[0], -a[1], -a[2]])
    _, poles = design_human_gains.design()
    expected = np.exp(poles * STEP)
    # measured 1.44e-4 (the identification's fit on 600 samples); bound 1.4x
    np.testing.assert_allclose(np.sort_complex(identified), np.sort_complex(expected), atol=2e-4)


def test_weakness_scales_the_muscle_force():
    forces = []
    for strength in (1.0, 0.4):
        fmu = human(strength=strength, **{"t[1]": 0.05, "x_hand[2]": 0.01})
        for k in range(200):
            fmu.step(k * STEP, STEP)
        forces.append(fmu.get(["u[1]", "u[2]"]))
        fmu.terminate()
    np.testing.assert_allclose(forces[1], 0.4 * forces[0], rtol=1e-14)
    assert np.all(np.abs(forces[0]) > 0.9)  # measured |u| = 14.3 and 2.9 N: a force to scale


def test_passive_hand_applies_no_force():
    fmu = human(passive=True, tremor_amplitude=2.0, motor_noise=0.3, **{"t[1]": 0.1})
    u = []
    for k in range(100):
        fmu.step(k * STEP, STEP)
        u.append(fmu.get(["u[1]", "u[2]"]))
    assert np.all(np.array(u) == 0.0)
    fmu.terminate()


def test_tremor_has_its_frequency_and_amplitude():
    """Hand on a still target: the command stays zero and u is the tremor alone."""
    fmu = human(tremor_amplitude=0.8, tremor_frequency=7.0)
    u = []
    for k in range(4000):
        fmu.step(k * STEP, STEP)
        u.append(fmu.get(["u[1]"])[0])
    fmu.terminate()
    u = np.array(u)
    spectrum = np.abs(np.fft.rfft(u)) * 2 / len(u)
    freqs = np.fft.rfftfreq(len(u), STEP)
    assert freqs[np.argmax(spectrum)] == pytest.approx(7.0, abs=0.25)
    assert np.max(np.abs(u)) == pytest.approx(0.8, rel=4e-7)  # the samples miss the crest by 1.2e-7


def test_motor_noise_grows_with_the_force():
    """Signal-dependent noise: its standard deviation is motor_noise * |u|."""
    for offset in (0.02, 0.08):
        fmu = human(motor_noise=0.1, seed=5, **{"t[1]": offset})
        u = []
        for k in range(6000):
            fmu.step(k * STEP, STEP)
            if k >= 1000:  # after activation has settled
                u.append(fmu.get(["u[1]"])[0])
        fmu.terminate()
        u = np.array(u)
        # seeded: measured 0.10074 for both offsets (5000 samples); bound 3x that 0.74 %
        assert np.std(u) / abs(np.mean(u)) == pytest.approx(0.1, rel=0.022)


def run_noisy(seed, steps=300, state_at=None):
    fmu = human(seed=seed, visual_noise=0.002, visual_noise_velocity=0.01, motor_noise=0.1, tremor_amplitude=0.3,
                **{"t[1]": 0.05})
    out, rows, saved = fmu.resolve(["u[1]", "u[2]", "t_perceived[1]"]), [], None
    for k in range(steps):
        if k == state_at:
            saved = fmu.get_state()
        fmu.step(k * STEP, STEP)
        rows.append(fmu.get_outputs(out))
    return fmu, np.array(rows), saved


def test_same_seed_same_run_and_different_seed_different_run():
    a, ra, _ = run_noisy(3)
    b, rb, _ = run_noisy(3)
    c, rc, _ = run_noisy(4)
    np.testing.assert_array_equal(ra, rb)
    assert not np.array_equal(ra, rc)
    for f in (a, b, c):
        f.terminate()


def test_state_round_trip_continues_the_noise_and_the_delay_buffer():
    fmu, rows, saved = run_noisy(8, steps=300, state_at=150)
    blob = fmu.serialize_state(saved)
    fmu.set_state(saved)
    out = fmu.resolve(["u[1]", "u[2]", "t_perceived[1]"])
    again = []
    for k in range(150, 300):
        fmu.step(k * STEP, STEP)
        again.append(fmu.get_outputs(out))
    np.testing.assert_array_equal(np.array(again), rows[150:])
    other = human()
    other.set_state(other.deserialize_state(blob))
    again = []
    for k in range(150, 300):
        other.step(k * STEP, STEP)
        again.append(other.get_outputs(out))
    np.testing.assert_array_equal(np.array(again), rows[150:])
    fmu.terminate(), other.terminate()


# ---------------------------------------------------------------- closed loop with the arm
def circle(t, centre, radius=0.05, freq=0.1):
    w = 2 * np.pi * freq
    c, s = np.cos(w * t), np.sin(w * t)
    return (centre + radius * np.array([c, s]), radius * w * np.array([-s, c]), -radius * w * w * np.array([c, s]))


def track(subject: dict, seconds=10.0):
    """The subject wears the passive 2-DOF arm (zero robot torque) and tracks a slow
    circle; returns the RMS end-effector error after a 2 s settling time."""
    arm = FmuComponent(fmu_path("exo_arm"), "arm")
    arm.initialize(0.0)
    x0 = arm.get(["x[1]", "x[2]"])
    centre = x0 - np.array([0.05, 0.0])
    p, v, a = circle(0.0, centre)
    hum = FmuComponent(fmu_path("human_hand"), "human")
    hum.set_parameters({**subject, "t[1]": p[0], "t[2]": p[1], "td[1]": v[0], "td[2]": v[1], "tdd[1]": a[0],
                        "tdd[2]": a[1], "x_hand[1]": x0[0], "x_hand[2]": x0[1]})
    hum.initialize(0.0)
    h_in, h_out = hum.resolve(TARGET + HAND), hum.resolve(["u[1]", "u[2]"])
    a_in, a_out = arm.resolve(["u[1]", "u[2]"]), arm.resolve(HAND + ["x[1]", "x[2]"])
    errors = []
    for k in range(int(round(seconds / STEP))):
        t = k * STEP
        p, v, a = circle(t, centre)
        y = arm.get_outputs(a_out)
        hum.set_inputs(h_in, np.concatenate([p, v, a, y[:4]]))
        arm.set_inputs(a_in, hum.get_outputs(h_out))
        hum.step(t, STEP)
        arm.step(t, STEP)
        if t >= 2.0:
            errors.append(np.linalg.norm(arm.get_outputs(a_out)[4:] - circle(t + STEP, centre)[0]))
    arm.terminate(), hum.terminate()
    return float(np.sqrt(np.mean(np.square(errors))))


@pytest.fixture(scope="module")
def subjects():
    with open(ROOT / "scenarios" / "subjects.toml", "rb") as f:
        return tomllib.load(f)["subjects"]


def test_healthy_subject_tracks_a_slow_target_within_a_few_millimetres():
    err = track({})
    print(f"healthy default subject: {1e3 * err:.2f} mm RMS")
    assert err < 0.004


def test_delayed_noisy_weak_subject_tracks_measurably_worse():
    healthy = track({})
    impaired = track({"visual_delay": 0.2, "prediction": False, "visual_noise": 0.003, "strength": 0.6,
                      "motor_noise": 0.2, "tremor_amplitude": 1.0})
    print(f"healthy {1e3 * healthy:.2f} mm, impaired {1e3 * impaired:.2f} mm")
    assert impaired > 2.0 * healthy


def test_each_pair_has_a_better_tracker_and_it_has_the_higher_fim(subjects):
    for group in (1, 2, 3):
        pair = {k: s for k, s in subjects.items() if s["group"] == group}
        assert len(pair) == 2 and all(116 <= s["fim"] <= 125 for s in pair.values())
        errors = {k: track(s["human_hand"]) for k, s in pair.items()}
        better_by_fim = max(pair, key=lambda k: pair[k]["fim"])
        print(group, {k: f"{1e3 * e:.2f} mm" for k, e in errors.items()})
        assert min(errors, key=errors.get) == better_by_fim


def test_linearized_hand_on_arm_closed_loop_is_stable():
    """The human's law (gains from the table) on the real hand-on-arm mechanics: the
    2-DOF arm with friction, the cuff and the 1.5 kg hand, linearized at the default
    pose. Its poles are not exactly the design's: the arm's task-space inertia is
    anisotropic (0.9 and 4.0 kg) where the design assumes one mass. It must be
    stable, with every mode settling within a second."""
    from reference_arm import ReferenceArm

    starts = {v.name: v.start[0] for v in human_table().variables if v.start}
    K = np.array([starts["K_p"], starts["K_v"], starts["K_a"]])
    md = starts["design_mass"]
    ref = ReferenceArm("exo_arm")
    n, m = ref.n, ref.m
    s0 = ref.initial_state()
    goal = s0[2 * n:2 * n + m].copy()

    def closed_loop(z):
        s, u = z[:2 * n + 2 * m], z[2 * n + 2 * m:]
        xh, xdh = s[2 * n:2 * n + m], s[2 * n + m:]
        du = -K[2] * u + md * (-K[0] * (xh - goal) - K[1] * xdh)
        return np.concatenate([ref.rhs(s, np.zeros(n), u), du])

    z0 = np.concatenate([s0, np.zeros(m)])
    A = np.column_stack([(closed_loop(z0 + d) - closed_loop(z0 - d)) / 2e-7 for d in np.eye(len(z0)) * 1e-7])
    poles = np.linalg.eigvals(A)
    print("hand-on-arm closed-loop poles:", np.round(np.sort_complex(poles), 2))
    assert np.max(poles.real) < -1.0


def human_table():
    from conftest import fmugen
    return fmugen.load_model(ROOT / "fmus" / "human_hand" / "variables.toml", "human_hand")
