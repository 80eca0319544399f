"""The target FMU: analytic derivatives, the workspace, seeds, and the table kind."""
import numpy as np
import pytest

from conftest import fmu_path
from orchestrator.cosim import FmuComponent

STEP = 1e-3
OUT = ["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"]


def record(seconds, **params):
    fmu = FmuComponent(fmu_path("target"), "target")
    fmu.set_parameters(params)
    fmu.initialize(0.0)
    out = fmu.resolve(OUT)
    rows = [fmu.get_outputs(out)]
    for k in range(int(round(seconds / STEP))):
        fmu.step(k * STEP, STEP)
        rows.append(fmu.get_outputs(out))
    fmu.terminate()
    return np.array(rows)


@pytest.mark.parametrize("params", [{"kind": 0}, {"kind": 0, "seed": 7, "components": 9, "f_max": 0.8},
                                    {"kind": 1}, {"kind": 2}, {"kind": 0, "fade_in": 2.0},
                                    {"kind": 1, "fade_in": 1.5}])
def test_analytic_derivatives_match_central_differences(params):
    # the table (20 s) is checked strictly inside its time range: at its ends the
    # target stops, a documented jump in velocity
    r = record(19.5, **params)[1:]
    pos, vel, acc = r[:, 0:2], r[:, 2:4], r[:, 4:6]
    fd_vel = (pos[2:] - pos[:-2]) / (2 * STEP)
    fd_acc = (vel[2:] - vel[:-2]) / (2 * STEP)
    # central differences are exact to O(h^2) times the next derivative
    assert np.max(np.abs(fd_vel - vel[1:-1])) <= 1e-6 * max(1.0, np.max(np.abs(vel)))
    # the quintic fade-in is C2: its jerk jumps at t = fade_in, where a central
    # difference of the acceleration is off by h/4 times the jump; skip that sample
    smooth = np.ones(len(fd_acc), bool)
    if params.get("fade_in"):
        k_end = int(round(params["fade_in"] / STEP)) - 2  # index into the differenced rows
        smooth[k_end - 1:k_end + 2] = False
    assert np.max(np.abs(fd_acc - acc[1:-1])[smooth]) <= 1e-5 * max(1.0, np.max(np.abs(acc)))
    assert np.ptp(pos[:, 0]) > 0.01  # it moves


@pytest.mark.parametrize("kind", [0, 1])
def test_fade_in_starts_at_rest_on_the_centre_and_ends_on_the_plain_motion(kind):
    blended, plain = record(3.0, kind=kind, fade_in=2.0), record(3.0, kind=kind)
    np.testing.assert_allclose(blended[0], [0.15, 0.40, 0, 0, 0, 0], atol=1e-15)
    assert np.max(np.abs(plain[0, 2:4])) > 1e-3  # without the blend it starts moving
    np.testing.assert_array_equal(blended[2001:], plain[2001:])  # t > 2 s: the plain motion


def test_default_multisine_stays_inside_the_reachable_workspace():
    """Two-link arm l1 = 0.32, l2 = 0.28 at the origin: the target keeps within its box
    and the elbow angle that reaches it stays well away from 0 (stretched) and inside
    the elbow's limits."""
    r = record(120.0)
    pos = r[:, 0:2]
    assert np.max(np.abs(pos - [0.15, 0.4])) <= 0.05 + 1e-12
    l1, l2 = 0.32, 0.28
    reach = np.linalg.norm(pos, axis=1)
    cos_elbow = (reach**2 - l1**2 - l2**2) / (2 * l1 * l2)
    elbow = np.arccos(np.clip(cos_elbow, -1, 1))
    assert np.min(elbow) > 0.5 and np.max(elbow) < 2.5


def test_seeds_decide_the_multisine():
    a, b, c = record(5.0, seed=3), record(5.0, seed=3), record(5.0, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_table_passes_through_its_rows_and_holds_after_the_end():
    data = np.loadtxt(fmu_path("target").parent.parent.parent / "fmus" / "target" / "resources" /
                      "target_table.csv", delimiter=",", skiprows=1)
    r = record(22.0, kind=2)
    for time, x, y in data[::8]:
        k = int(round(time / STEP))
        np.testing.assert_allclose(r[k, 0:2], [x, y], atol=1e-12)
    assert np.all(r[-500:, 2:] == 0.0) and np.all(r[-500:, 0:2] == r[-1, 0:2])
