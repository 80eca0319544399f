"""The performance indices against the papers' own definitions, written out here on
random signals and on signals whose integrals are known in closed form.

- paper A, Sec. V-B, and paper B, Sec. VI: L2[e] = sqrt((1/T_f) int_0^T_f |e|^2 dt), and
  L2[tau] (B's L2[U]) the same;
- paper B: e_F = max |e(t)| over T_f - 2 <= t <= T_f; U_m = max |U(t)|;
- paper B, Table I: D = (1/N) sum_i sqrt((F_m1(i) - F^_m1(i))^2 + (F_m2(i) - F^_m2(i))^2);
- paper A: omega = 0 inside the human region (the controller's `region` output reads
  0 there).

Choices of this project, named: the integral by the trapezoidal rule over the samples;
|.| the Euclidean norm over a vector's components (for U_m too, where paper B tabulates
each joint: ``U_M_OVER_JOINTS``); e the end effector against the *target* (paper A's
Table III), and L2_e_ref against the arm's own reference; the estimator's f_hat predicts
f_sensor in f_sensor's own convention (so F_m - F^_m is f_sensor - f_hat)."""
import math

import numpy as np
import pytest

from orchestrator.experiments import metrics

H = 1e-3


def trapezoid(t, y):
    return sum(0.5 * (y[k] + y[k + 1]) * (t[k + 1] - t[k]) for k in range(len(t) - 1))


def paper_l2(t, e):
    e = np.asarray(e, float).reshape(len(t), -1)
    return math.sqrt(trapezoid(t, [float(row @ row) for row in e]) / (t[-1] - t[0]))


@pytest.fixture
def run():
    """6 s of random signals of one arm, with an outlier in the first 2 s and one in the last."""
    rng = np.random.default_rng(7)
    t = np.arange(6001) * H
    target = np.column_stack([0.15 + 0.05 * np.sin(t), 0.4 + 0.05 * np.cos(1.3 * t)])
    x = target + rng.normal(0, 0.003, (t.size, 2))
    x_ref = target + rng.normal(0, 0.01, (t.size, 2))
    x[500] = target[500] + [0.04, -0.03]   # |e| = 0.05 early: not in e_F
    x[5500] = target[5500] + [0.012, 0.016]  # |e| = 0.02 in the last 2 s
    tau = rng.normal(0, 2.0, (t.size, 2))
    tau[3000] = [3.0, 14.0]  # the peak by norm (14.3) is not the peak component of another sample
    tau[4000] = [-14.1, 0.0]
    f_sensor = rng.normal(0, 3.0, (t.size, 2))
    f_hat = f_sensor + rng.normal(0, 0.2, (t.size, 2))
    region = (np.sin(3 * t) > 0.2).astype(float)  # 1 = robot region
    violation = np.zeros(t.size)
    violation[[100, 101, 4000]] = 1.0
    return dict(time=t, x=x, target=target, x_ref=x_ref, tau=tau, f_sensor=f_sensor, region=region,
                violation=violation, f_hat=f_hat)


def test_every_index_is_the_papers_definition(run):
    m = metrics.arm_metrics(**run)
    t = run["time"]
    e = run["x"] - run["target"]
    assert m["L2_e"] == pytest.approx(paper_l2(t, e), rel=1e-12)
    assert m["L2_e_ref"] == pytest.approx(paper_l2(t, run["x"] - run["x_ref"]), rel=1e-12)
    assert m["L2_tau"] == pytest.approx(paper_l2(t, run["tau"]), rel=1e-12)
    last = t >= t[-1] - 2.0 - 1e-12
    assert m["e_F"] == pytest.approx(max(np.linalg.norm(e[k]) for k in np.flatnonzero(last)), rel=1e-15)
    assert m["e_F"] == pytest.approx(0.02, rel=1e-9)  # the outlier of the last 2 s, not the 0.05 m one
    assert m["U_m"] == pytest.approx(max(np.linalg.norm(row) for row in run["tau"]), rel=1e-15)  # U_M_OVER_JOINTS
    assert m["U_m"] == pytest.approx(math.hypot(3.0, 14.0), rel=1e-12)
    D = sum(math.sqrt((run["f_sensor"][i, 0] - run["f_hat"][i, 0]) ** 2 + (run["f_sensor"][i, 1] - run["f_hat"][i, 1])
                      ** 2) for i in range(t.size)) / t.size
    assert m["D"] == pytest.approx(D, rel=1e-12)
    inside = run["region"] < 0.5  # omega = 0
    assert m["fraction_in_human_region"] == pytest.approx(np.count_nonzero(inside) / t.size, rel=1e-15)
    assert m["fraction_in_robot_region"] == pytest.approx(1 - np.count_nonzero(inside) / t.size, rel=1e-12)
    assert m["time_in_human_region"] == pytest.approx(H * np.count_nonzero(inside[:-1]), rel=1e-12)
    assert m["barrier_violations"] == 3


def test_l2_is_normalised_by_the_duration_not_the_sample_count():
    """e(t) = t on [0, T]: (1/T) int t^2 dt = T^2/3, for any sampling of the same span."""
    for T, n in ((4.0, 4001), (4.0, 801), (10.0, 2001)):
        t = np.linspace(0.0, T, n)
        assert metrics.l2(t, t) == pytest.approx(T / math.sqrt(3), rel=1e-5)
    # a constant vector error of norm A: L2 = A, the Euclidean norm of the components
    t = np.arange(3001) * H
    assert metrics.l2(t, np.tile([0.03, 0.04], (t.size, 1))) == pytest.approx(0.05, rel=1e-12)


def test_e_f_looks_only_at_the_last_two_seconds():
    t = np.arange(8001) * H
    e = np.zeros(t.size)
    e[1000] = 9.0  # early, ignored
    e[6000 + 1] = 0.25
    assert metrics.final_error(t, e) == 0.25
    e[5999] = 0.5  # 2.001 s before the end: outside the window
    assert metrics.final_error(t, e) == 0.25
