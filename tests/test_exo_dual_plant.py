"""exo_dual as an FMU: its defaults and subjects put the pen on the drawn circle, the
contact force is the documented penalty law, a contact too stiff for the step is refused
naming the parameter, the board's force sensor reads the contact at rest, and instances,
states, resets and the sensor noise behave as exo_arm's (test_instances_and_state.py)."""
import math
import sys
import tomllib

import numpy as np
import pinocchio as pin
import pytest

from conftest import ROOT, fmu_path
from orchestrator.cosim import FmuComponent
from orchestrator.cosim.errors import ComponentError
from reference_dual import DualLib, PinArms, defaults

STEP = 1e-3
N, M = 5, 6
SUBJECTS = ROOT / "scenarios" / "subjects_paperB.toml"


def tool():
    """The package behind tools/paperB_plant.py."""
    sys.path.insert(0, str(ROOT / "tools"))
    import paperb_plant
    return paperb_plant


def subjects():
    with open(SUBJECTS, "rb") as f:
        return tomllib.load(f)["subjects"]


def make(params=None):
    fmu = FmuComponent(fmu_path("exo_dual"), "dual")
    fmu.set_parameters(params or {})
    fmu.initialize(0.0)
    return fmu


def flat(params: dict) -> dict:
    """{"joint.q0": [..]} -> {"joint[1].q0": ..}; nested lists too."""
    out = {}
    for key, value in params.items():
        if not isinstance(value, list):
            out[key] = value
            continue
        head, _, tail = key.partition(".")
        for i, v in enumerate(value):
            if isinstance(v, list):
                for j, w in enumerate(v):
                    out[f"{head}[{i + 1}].{tail}[{j + 1}]" if tail else f"{key}[{i + 1},{j + 1}]"] = float(w)
            else:
                out[f"{head}[{i + 1}].{tail}" if tail else f"{key}[{i + 1}]"] = float(v)
    return out


def test_the_tool_wrote_the_urdfs_the_subjects_and_the_default_q0():
    plant = tool()
    assert plant.write(check=True) == 0, "run tools/paperB_plant.py"
    # the default is the tool's q0 rounded to its grid (tools/paperB_plant.py: DECIMALS)
    np.testing.assert_allclose(defaults()["joint.q0"], plant.reference_q0(), rtol=0, atol=plant.CHECK_ATOL)


@pytest.mark.parametrize("name", [None, "subject1", "subject2", "subject3", "subject4", "subject5"])
def test_q0_puts_the_pen_on_the_path_start_perpendicular_to_the_board(name):
    p = defaults()
    params = flat(subjects()[name]["exo_dual"]) if name else {}
    fmu = make(params)
    x_co, err, contact = fmu.get(["x_co[1]", "x_co[2]", "x_co[3]"]), fmu.get(["path_error"])[0], fmu.get(["contact"])[0]
    start = np.array([*p["path_centre"], 0.0]) + p["path_radius"] * np.array([1.0, 0.0, 0.0])
    np.testing.assert_allclose(x_co, start, rtol=0, atol=1e-12)
    assert abs(err) < 1e-12 and contact in (0.0, 1.0)
    # the pen's axis in board coordinates is the board's normal (the C kinematics)
    q = fmu.get([f"q[{i + 1}]" for i in range(N)])
    fmu.terminate()
    if name is None:
        a = DualLib().frames(q, np.zeros(N))["a_co"]
        np.testing.assert_allclose(a, [0.0, 0.0, 1.0], atol=1e-12)


def test_every_subject_can_draw_the_whole_circle_within_the_joint_limits():
    plant = tool()
    ref = plant.build(plant.REFERENCE)
    p = defaults()
    for s in plant.PAPER_B_SUBJECTS:
        lo, hi = plant.subject_tables(s, ref)["_joint_range"]
        margin = min(np.min(lo - p["joint.q_min"]), np.min(p["joint.q_max"] - hi))
        print(f"{s['name']}: joints over the circle {np.round(lo, 3)} .. {np.round(hi, 3)}, margin {margin:.3f} rad")
        assert margin > 0.1, s["name"]


def test_the_contact_force_is_the_penalty_law():
    """Along a run that lands, presses, slides and lifts off, every output of the contact
    is the documented law of the FMU's own x_co and xd_co."""
    p = defaults()
    k, c, mu, v_eps = p["contact_stiffness"], p["contact_damping"], 0.3, p["contact_friction_velocity"]
    fmu = make({"contact_friction": mu, "joint[3].q0": float(p["joint.q0"][2]) + 0.02})  # the pen above the board
    tau = fmu.resolve([f"tau[{i + 1}]" for i in range(N)])
    names = ["x_co[1]", "x_co[2]", "x_co[3]", "xd_co[1]", "xd_co[2]", "xd_co[3]", "lambda_n", "f_tangential[1]",
             "f_tangential[2]", "contact", "penetration"]
    out = fmu.resolve(names)
    seen = {"pressing": 0, "sliding": 0, "clipped": 0, "off": 0}
    worst = 0.0
    for step in range(3000):
        t = step * STEP
        # the left arm pushed down and sideways, then lifted
        fmu.set_inputs(tau, [2.0 * math.sin(3 * t), -3.0 if t < 2.0 else 6.0, -2.0 if t < 2.0 else 6.0, 0.0, 0.0])
        fmu.step(t, STEP)
        y = dict(zip(names, fmu.get_outputs(out)))
        x, xd = np.array([y["x_co[1]"], y["x_co[2]"], y["x_co[3]"]]), np.array([y["xd_co[1]"], y["xd_co[2]"],
                                                                                 y["xd_co[3]"]])
        d = -x[2]
        touching = 0 < d < p["board_thickness"] and math.hypot(x[0], x[1]) <= p["board_radius"]
        fn = max(0.0, k * d - c * xd[2]) if touching else 0.0
        ft = -mu * fn * xd[:2] / math.sqrt(xd[:2] @ xd[:2] + v_eps**2)
        want = [-fn, -ft[0], -ft[1], float(touching), d if touching else 0.0]
        got = [y["lambda_n"], y["f_tangential[1]"], y["f_tangential[2]"], y["contact"], y["penetration"]]
        worst = max(worst, np.max(np.abs(np.array(got) - want)))
        seen["pressing"] += fn > 1.0
        seen["sliding"] += fn > 1.0 and np.linalg.norm(xd[:2]) > 0.01
        seen["clipped"] += touching and fn == 0.0
        seen["off"] += not touching
    fmu.terminate()
    print(f"contact law: worst deviation {worst:.1e} N; steps {seen}")
    assert worst <= 1e-12
    assert all(v > 0 for v in seen.values()), seen


def test_the_contact_acts_only_within_the_board_thickness():
    """The pen put at rest above the board, in it, and deeper than its thickness (off its
    underside, where nothing pushes): at initialization the contact outputs are the law
    of the FMU's own x_co on each side of both faces (the run above never goes deeper
    than a few millimetres)."""
    p = defaults()
    k, c, thickness = p["contact_stiffness"], p["contact_damping"], p["board_thickness"]
    seen = {"above": 0, "inside": 0, "below": 0}
    for offset in np.linspace(-0.08, 0.01, 19):  # the left elbow: about -21 to +2.6 mm of the tip's height
        fmu = make({"joint[3].q0": float(p["joint.q0"][2]) + offset})
        x, xd_z, lam, contact, depth = fmu.get(["x_co[1]", "x_co[2]", "x_co[3]"]), fmu.get(["xd_co[3]"])[0], \
            *fmu.get(["lambda_n", "contact", "penetration"])
        fmu.terminate()
        d = -x[2]
        touching = 0 < d < thickness and math.hypot(x[0], x[1]) <= p["board_radius"]
        assert contact == float(touching) and depth == (d if touching else 0.0), (offset, d)
        assert lam == pytest.approx(-max(0.0, k * d - c * xd_z) if touching else 0.0, rel=1e-12, abs=1e-12)
        seen["above" if d <= 0 else "inside" if d < thickness else "below"] += 1
    assert all(v > 0 for v in seen.values()), seen


def test_the_contact_stiffness_limit_is_both_arms_effective_masses():
    """The refusal at its limits (just below taken, just above refused, and as its message
    says), 0.25 / (h^2 (1/m_L + 1/m_R)) for the stiffness and
    0.5 / (h (1/m_L + 1/m_R)) for the damping (dual.c: check_stiffness), against the pen's
    and the board's effective masses along the board normal at q0 from pinocchio's mass
    matrices and frame Jacobians, 1/m = n^T J M^-1 J^T n."""
    p, arms = defaults(), PinArms()
    q0, h = p["joint.q0"], p["solver_step"]
    pen, board = arms.placements(q0)
    normal, tip = board.rotation[:, 2], pen.translation
    inverse_masses = []
    for model, data, q, frame, lever in ((arms.L, arms.dL, q0[:arms.nA], arms.pen, None),
                                         (arms.R, arms.dR, q0[arms.nA:], arms.board, tip - board.translation)):
        J6 = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        J = J6[:3] if lever is None else J6[:3] - pin.skew(lever) @ J6[3:]  # the tip as a point of the board
        Mq = pin.crba(model, data, q)
        Mq = np.triu(Mq) + np.triu(Mq, 1).T
        jn = J.T @ normal
        inverse_masses.append(jn @ np.linalg.solve(Mq, jn))
    mobility = sum(inverse_masses)
    for name, value, want in (("contact_stiffness", 1e6, 0.25 / (h * h * mobility)),
                              ("contact_damping", 1e4, 0.5 / (h * mobility))):
        fmu = FmuComponent(fmu_path("exo_dual"), "dual")
        fmu.set_parameters({name: value})
        with pytest.raises(ComponentError, match=rf"need {name} <= ") as err:
            fmu.initialize(0.0)
        fmu.terminate()
        got = float(err.value.args[0].split(f"need {name} <= ")[1].split(" ")[0])
        print(f"{name}: limit {got:g}, pinocchio {want:g}; effective masses {1 / inverse_masses[0]:.3f} kg (pen), "
              f"{1 / inverse_masses[1]:.3f} kg (board)")
        assert got == pytest.approx(want, rel=1e-5)  # the message prints 6 significant digits
        make({name: 0.99 * want}).terminate()  # and the refusal itself sits there: just below, it initializes
        with pytest.raises(ComponentError, match=name):
            make({name: 1.01 * want})


def test_a_contact_too_stiff_for_the_step_is_refused_naming_it():
    fmu = FmuComponent(fmu_path("exo_dual"), "dual")
    fmu.set_parameters({"contact_stiffness": 1e6})
    with pytest.raises(ComponentError, match=r"parameter contact_stiffness: 1e\+06 N/m .*need contact_stiffness <= "
                                             r"(\d+(\.\d+)?) N/m") as err:
        fmu.initialize(0.0)
    limit = float(err.value.args[0].split("need contact_stiffness <= ")[1].split(" ")[0])
    fmu.terminate()
    assert 2e4 < limit < 1e6
    make({"contact_stiffness": 0.99 * limit}).terminate()  # just below the limit it initializes
    with pytest.raises(ComponentError, match="contact_stiffness"):
        make({"contact_stiffness": 1.01 * limit})
    # the same holds at a finer solver step: the limit grows with 1 / h^2
    make({"contact_stiffness": 3.9 * limit, "solver_step": 5e-4}).terminate()


def test_the_board_sensor_reads_the_contact_at_rest():
    """Held still with the pen pressing, the right arm's sensor (weight compensated) reads
    the contact force on the board and its moment about the board frame's origin."""
    p = defaults()
    fmu = make({"joint[3].q0": float(p["joint.q0"][2]) - 0.01, "contact_friction": 0.0})
    # hold every joint where it is: stiff PD at 1 kHz, with the gravity the arms settle in
    tau = fmu.resolve([f"tau[{i + 1}]" for i in range(N)])
    q_h, qd_h = fmu.resolve([f"q[{i + 1}]" for i in range(N)]), fmu.resolve([f"qd[{i + 1}]" for i in range(N)])
    out = fmu.resolve(["x_co[1]", "x_co[2]", "x_co[3]", "lambda_n", "f_tangential[1]", "f_tangential[2]",
                       "board_force[1]", "board_force[2]", "board_force[3]", "board_torque[1]", "board_torque[2]",
                       "board_torque[3]"])
    q_ref = fmu.get_outputs(q_h)
    integral = np.zeros(N)
    for step in range(4000):
        q, qd = fmu.get_outputs(q_h), fmu.get_outputs(qd_h)
        integral += (q_ref - q) * STEP
        fmu.set_inputs(tau, 200.0 * (q_ref - q) + 400.0 * integral - 8.0 * qd)
        fmu.step(step * STEP, STEP)
    y = fmu.get_outputs(out)
    fmu.terminate()
    x_co, lam, ft, F, T = y[:3], y[3], y[4:6], y[6:9], y[9:12]
    f_board = np.array([ft[0], ft[1], lam])
    print(f"at rest: lambda {lam:.4f} N, sensor {F}, torque {T}, x_co x f {np.cross(x_co, f_board)}")
    assert lam < -1.0
    # to the board's residual motion (the joints creep on their smoothed Coulomb friction):
    # measured 7.9e-4 N of 16.7 N, and 2.3e-5 N.m
    np.testing.assert_allclose(F, f_board, atol=2e-3)
    np.testing.assert_allclose(T, np.cross(x_co, f_board), atol=1e-3)


# ---------------------------------------------------------------- instances and states (as exo_arm's)
def drive(fmu, t0, steps):
    tau_h, u_h = fmu.resolve([f"tau[{i + 1}]" for i in range(N)]), fmu.resolve([f"u[{k + 1}]" for k in range(M)])
    out_h = fmu.resolve([f"q[{i + 1}]" for i in range(N)] + [f"x_hand[{k + 1}]" for k in range(M)] +
                        [f"f_sensor[{k + 1}]" for k in range(M)] + ["lambda_n", "board_force[3]"])
    rows = []
    for k in range(steps):
        t = t0 + k * STEP
        fmu.set_inputs(tau_h, 0.5 * np.sin(3 * t + np.arange(N)) - np.array([0.0, 0.0, 1.0, 0.0, 0.0]))
        fmu.set_inputs(u_h, 2.0 * np.cos(2 * t + np.arange(M)))
        fmu.step(t, STEP)
        rows.append(fmu.get_outputs(out_h))
    return np.array(rows)


def noisy(params=None):
    return make({"sensor_noise": 0.5, **(params or {})})


def test_two_instances_stay_independent_and_states_continue_bit_for_bit():
    a, b = noisy(), noisy({"hand_mass": 0.8, "sensor_seed": 9})
    ref_a, ref_b = drive(a, 0.0, 300), drive(b, 0.0, 300)
    a.terminate(), b.terminate()
    a, b = noisy(), noisy({"hand_mass": 0.8, "sensor_seed": 9})
    got_a, got_b = [], []
    for k in range(300):
        got_a.append(drive(a, k * STEP, 1)[0])
        got_b.append(drive(b, k * STEP, 1)[0])
    np.testing.assert_array_equal(np.array(got_a), ref_a)
    np.testing.assert_array_equal(np.array(got_b), ref_b)
    assert not np.array_equal(ref_a, ref_b)
    assert np.ptp(ref_a[:, -2]) > 0.5  # the contact acted
    state = a.get_state()
    first = drive(a, 0.3, 300)
    a.set_state(state)
    np.testing.assert_array_equal(drive(a, 0.3, 300), first)
    blob = a.serialize_state(state)
    other = noisy()
    other.set_state(other.deserialize_state(blob))
    np.testing.assert_array_equal(drive(other, 0.3, 300), first)
    a.terminate(), b.terminate(), other.terminate()


def test_reset_restores_the_start_values_and_the_noise_is_seeded():
    expected = drive(noisy(), 0.0, 100)
    fmu = FmuComponent(fmu_path("exo_dual"), "dual")
    fmu.set_parameters({"board_mass": 0.8, "sensor_noise": 0.5})
    fmu.initialize(0.0)
    drive(fmu, 0.0, 50)
    fmu.reset()
    fmu.set_parameters({"sensor_noise": 0.5})
    fmu.initialize(0.0)
    np.testing.assert_array_equal(drive(fmu, 0.0, 100), expected)
    fmu.terminate()
    runs = {seed: drive(noisy({"sensor_seed": seed}), 0.0, 100) for seed in (1, 2)}
    np.testing.assert_array_equal(runs[1], expected)
    assert not np.array_equal(runs[1][:, -1], runs[2][:, -1])  # the board sensor's noise too
