"""The papers' indices on random signals, against formulas written out here one sample at
a time, on signals where a plausible wrong formula gives another number: a signed error
(|mean e| != mean |e|), uneven sampling (the trapezoid is not a plain mean), a circle that
starts at any angle and is drawn either way round, a region flag that switches often.

- orchestrator.experiments.metrics: docs/papers.md "Metrics" (paper A Sec. V-B; paper B
  Sec. VI and Table I);
- orchestrator.experiments.paper_b.metrics: paper B Table I (D), the force loop's lambda
  statistics, Fig. 10's completion time (a lap: the angle about the centre has advanced by
  2 pi from where the pen started)."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from orchestrator.experiments import metrics
from orchestrator.experiments.paper_b import metrics as metrics_b
from test_paper_b_experiment import STEP, synthetic_trace

SETTINGS = settings(max_examples=60, deadline=None)
seeds = st.integers(0, 2**32 - 1)


def norms(signal):
    """|.| per sample, one sample at a time: abs of a scalar, the Euclidean norm of a row."""
    signal = np.asarray(signal, float)
    if signal.ndim == 1:
        return [abs(float(v)) for v in signal]
    return [math.sqrt(sum(float(c) ** 2 for c in row)) for row in signal]


def trapezoid_mean_square(t, values):
    total = sum(0.5 * (values[k] ** 2 + values[k + 1] ** 2) * (t[k + 1] - t[k]) for k in range(len(t) - 1))
    return total / (t[-1] - t[0])


def uneven_time(rng, n):
    """Sample times with steps between 0.5 ms and 3 ms, starting anywhere."""
    return rng.uniform(-5, 5) + np.concatenate([[0.0], np.cumsum(rng.uniform(5e-4, 3e-3, n - 1))])


def signed_signal(rng, n, columns):
    """A random error with a non-zero mean, so |mean| != mean |.| and sign matters."""
    shape = (n,) if columns == 1 else (n, columns)
    return rng.normal(rng.uniform(-1, 1), rng.uniform(0.1, 2), shape)


@SETTINGS
@given(seed=seeds, columns=st.sampled_from([1, 2, 3]), n=st.integers(3, 400))
def test_l2_is_the_trapezoidal_root_mean_square_over_the_span(seed, columns, n):
    rng = np.random.default_rng(seed)
    t, e = uneven_time(rng, n), signed_signal(rng, n, columns)
    assert metrics.l2(t, e) == pytest.approx(math.sqrt(trapezoid_mean_square(t, norms(e))), rel=1e-10)


def test_l2_refuses_a_span_that_is_not_positive():
    for t in ([1.0, 1.0], [2.0, 1.0]):
        with pytest.raises(ValueError, match="time span > 0"):
            metrics.l2(np.array(t), np.array([1.0, 2.0]))


@SETTINGS
@given(seed=seeds, columns=st.sampled_from([1, 2]), n=st.integers(2, 400), window=st.floats(0.0, 1.0))
def test_final_error_is_the_largest_norm_in_the_last_window(seed, columns, n, window):
    rng = np.random.default_rng(seed)
    t, e = uneven_time(rng, n), signed_signal(rng, n, columns)
    e_norm = norms(e)
    expected = max(e_norm[k] for k in range(n) if t[k] >= t[-1] - window - 1e-12)
    assert metrics.final_error(t, e, window=window) == expected


def test_final_error_holds_a_sample_exactly_window_before_the_end_and_none_earlier():
    t = np.arange(0, 5001) * 1e-3
    e = np.zeros(t.size)
    e[3000] = 7.0                  # t = 3.000 = 5 - 2: on the window's edge, inside
    e[2999] = 9.0                  # 1 ms earlier: outside
    assert metrics.final_error(t, e) == 7.0


@SETTINGS
@given(seed=seeds, columns=st.sampled_from([1, 2, 3]), n=st.integers(1, 300))
def test_peak_rms_and_mean_abs_are_their_definitions_on_signed_signals(seed, columns, n):
    rng = np.random.default_rng(seed)
    e = signed_signal(rng, n, columns)
    e_norm = norms(e)
    assert metrics.peak(e) == pytest.approx(max(e_norm), rel=1e-12)
    assert metrics.rms(e) == pytest.approx(math.sqrt(sum(v * v for v in e_norm) / n), rel=1e-12)
    assert metrics.mean_abs(e) == pytest.approx(sum(e_norm) / n, rel=1e-12)


def arm_run(rng, n):
    t = np.arange(n) * 1e-3 + rng.uniform(0, 3)
    target = rng.normal(0, 0.1, (n, 2))
    return dict(time=t, x=target + signed_signal(rng, n, 2) * 0.01, target=target,
                x_ref=target + signed_signal(rng, n, 2) * 0.01, tau=signed_signal(rng, n, 3),
                f_sensor=signed_signal(rng, n, 2), region=rng.choice([0.0, 0.5, 1.0], n),
                violation=rng.choice([0.0, 0.5, 0.6, 1.0], n))  # 0.5: a flag exactly on its threshold


@SETTINGS
@given(seed=seeds, n=st.integers(3, 300))
def test_arm_metrics_counts_regions_switches_and_violations_sample_by_sample(seed, n):
    rng = np.random.default_rng(seed)
    run = arm_run(rng, n)
    f_hat = run["f_sensor"] + signed_signal(rng, n, 2)
    margin = rng.choice([-0.01, 0.0, 0.01, 0.03], n) + rng.choice([0.0, 1.0], n) * rng.uniform(-0.01, 0.01, n)
    z = rng.normal(0, 0.01, (n, 2))
    m = metrics.arm_metrics(**run, f_hat=f_hat, z=z, barrier_margin=margin)
    omega = [r >= 0.5 for r in run["region"]]          # paper A's omega: 1 = robot region (0.5 counts as 1)
    human = [not w for w in omega]
    assert m["time_in_human_region"] == pytest.approx(1e-3 * sum(human[:-1]), rel=1e-9, abs=1e-15)
    assert m["fraction_in_human_region"] == pytest.approx(sum(human) / n, rel=1e-12)
    assert m["fraction_in_robot_region"] == pytest.approx(sum(omega) / n, rel=1e-12)
    assert m["region_switches"] == sum(omega[k] != omega[k + 1] for k in range(n - 1))
    assert m["barrier_violations"] == sum(v > 0.5 for v in run["violation"])
    assert m["rms_force"] == pytest.approx(math.sqrt(sum(v * v for v in norms(run["f_sensor"])) / n), rel=1e-12)
    assert m["D"] == pytest.approx(sum(norms(f_hat - run["f_sensor"])) / n, rel=1e-12)
    assert m["fraction_past_r_safe"] == pytest.approx(sum(g < 0 for g in margin) / n, rel=1e-12)  # on r_safe: not past
    assert m["min_barrier_margin"] == min(margin)
    dist = norms(z)
    r_safe = float(np.median(margin + np.array(dist)))
    if r_safe > 0:
        assert m["barrier_used"] == pytest.approx(max(dist) / r_safe, rel=1e-12)
    else:  # margins drawn apart from z can give no positive r_safe (seed 724, n = 3): no share of it
        assert math.isnan(m["barrier_used"])


def test_barrier_used_is_nan_when_the_barrier_radius_is_not_positive():
    rng = np.random.default_rng(3)
    run = arm_run(rng, 50)
    z = rng.normal(0, 0.01, (50, 2))
    on_barrier = -np.array(norms(z))          # r_safe - |z| with r_safe = 0
    m = metrics.arm_metrics(**run, z=z, barrier_margin=on_barrier)
    assert math.isnan(m["barrier_used"])
    assert "barrier_used" not in metrics.arm_metrics(**run, barrier_margin=on_barrier)  # no z, no ratio
    assert "D" not in m                                                                 # no estimator


@SETTINGS
@given(values=st.lists(st.tuples(st.integers(0, 50), st.integers(0, 50), st.floats(-10, 10), st.floats(-10, 10)),
                       min_size=1, max_size=5))
def test_average_sums_the_counts_and_averages_the_rest_over_the_arms(values):
    per_arm = {f"arm{i}": {"barrier_violations": v, "region_switches": s, "L2_e": a, f"only_arm{i}": b}
               for i, (v, s, a, b) in enumerate(values)}
    out = metrics.average(per_arm)
    assert out["barrier_violations"] == sum(v for v, _, _, _ in values)
    assert out["region_switches"] == sum(s for _, s, _, _ in values)
    assert out["L2_e"] == pytest.approx(sum(a for _, _, a, _ in values) / len(values), rel=1e-12, abs=1e-12)
    shared = {"barrier_violations", "region_switches", "L2_e"} | ({"only_arm0"} if len(values) == 1 else set())
    assert set(out) == shared


# ------------------------------------------------------------------ paper B
@SETTINGS
@given(phase0=st.floats(-math.pi, math.pi), rate=st.floats(0.3, 2.0), direction=st.sampled_from([1, -1]),
       cx=st.floats(-0.5, 0.5), cy=st.floats(-0.5, 0.5), radius=st.floats(0.01, 0.2))
def test_a_lap_ends_2_pi_after_the_starting_angle_whatever_it_is(phase0, rate, direction, cx, cy, radius):
    """A pen going round at `rate` rev/s from angle phase0: once round after 1/rate s when it
    goes anticlockwise (the angle advances), never when it goes the other way."""
    t = np.arange(0, 1.5 / rate, 1e-3)
    angle = phase0 + direction * 2 * np.pi * rate * t
    pts = np.column_stack([cx + radius * np.cos(angle), cy + radius * np.sin(angle)])
    done = metrics_b.lap_done_at(t, pts, [cx, cy])
    if direction < 0:
        assert done is None
    else:
        first = next(t[k] for k in range(t.size) if 2 * np.pi * rate * t[k] >= 2 * np.pi - 1e-9)
        assert done == pytest.approx(first, abs=1.5e-3)


def test_a_lap_counts_the_angle_unwrapped_across_minus_pi():
    """A circle that starts just below +pi crosses the atan2 branch cut at once: a count of
    the raw angle would see a jump of -2 pi, not a lap."""
    t = np.arange(0, 2.0, 1e-3)
    angle = (np.pi - 0.05) + 2 * np.pi * t / 1.5
    pts = np.column_stack([np.cos(angle), np.sin(angle)])
    assert metrics_b.lap_done_at(t, pts, [0.0, 0.0]) == pytest.approx(1.5, abs=1.5e-3)


def test_a_lap_is_done_at_the_sample_where_the_angle_has_advanced_by_exactly_2_pi():
    """The four cardinal points about a centre, anticlockwise from any of them: the fifth
    sample is back at the start, 2 pi round exactly (in floating point too: unwrap adds 2 pi)."""
    for start in range(4):
        quarter = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)]
        pts = np.array([quarter[(start + k) % 4] for k in range(5)]) * 0.05 + [0.3, -0.1]
        assert metrics_b.lap_done_at(np.arange(5.0), pts, [0.3, -0.1]) == 4.0


def signed_trace(seed):
    """synthetic_trace with lambda, F_m - F^_m, e1, e2, the tilt and safe mode random and
    signed, so that a mean of a signed quantity and a mean of its size differ."""
    trace, Jh, Jt, t, e1 = synthetic_trace(n=3001, seed=seed % 1000)
    rng = np.random.default_rng(seed)
    n = t.size
    col = {c: i for i, c in enumerate(trace.columns)}

    def put(name, values):
        values = np.asarray(values).reshape(n, -1)
        names = [name] if values.shape[1] == 1 else [f"{name}[{i}]" for i in range(1, values.shape[1] + 1)]
        for i, c in enumerate(names):
            trace.data[:, col[c]] = values[:, i]

    lam = -2.0 + rng.normal(rng.uniform(-0.2, 0.2), 0.3, n)
    put("plant.lambda_n", lam)
    f_m = rng.normal(0, 1, (n, 2))
    put("plant.f_sensor_board", f_m)
    f_hat = f_m + rng.normal(rng.uniform(-0.5, 0.5, 2), 0.3, (n, 2))
    put("estimator.f_hat", f_hat)
    e1 = rng.normal(0, 0.002, (n, 2))
    put("ctrl.e1", e1)
    e2 = rng.normal(0, 0.1, (n, 2))
    put("ctrl.e2", e2)
    constraint = rng.normal(0, 0.01, (n, 3))
    put("plant.constraint", constraint)
    contact = rng.choice([0.0, 0.5, 1.0], n)      # 0.5: the flag exactly on its threshold (no contact)
    put("plant.contact", contact)
    safe = np.zeros(n)
    start = int(rng.integers(1, n))
    safe[start:] = rng.choice([1, 3])
    put("ctrl.safe_mode", safe)
    hand, intention = rng.normal(0, 0.05, (n, 6)), rng.normal(0, 0.05, (n, 2))
    put("plant.x_hand", hand)
    put("human_left.intention", intention)
    K = rng.normal(300, 20, (n, 2))
    put("estimator.K_hat", K)
    B = rng.normal(12, 2, (n, 2))
    put("estimator.B_hat", B)
    return trace, t, dict(lam=lam, f_m=f_m, f_hat=f_hat, e1=e1, e2=e2, constraint=constraint, contact=contact,
                          safe=safe, start=start, K=K, B=B, hand=hand, intention=intention)


@settings(max_examples=25, deadline=None)
@given(seed=seeds, lambda_d=st.floats(-3.0, -1.0))
def test_paper_b_indices_are_their_definitions_on_signed_signals(seed, lambda_d):
    trace, t, s = signed_trace(seed)
    subject = {"human_left": {"path_centre": [0.0, 0.0]}}
    m = metrics_b.run_metrics(trace, subject, {"path_centre": [-0.08, 0.04]}, lambda_d=lambda_d)
    n = t.size
    late = [k for k in range(n) if t[k] >= 1.0]     # the force loop's statistics leave out the first second
    last = [k for k in range(n) if t[k] >= t[-1] - 2.0]
    # Table I: D = (1/N) sum |F_m - F^_m|, the Euclidean norm per sample
    assert m["D"] == pytest.approx(sum(norms(s["f_m"] - s["f_hat"])) / n, rel=1e-12)
    # the drawing hand (world x, y) against the subject's own intention X_e
    assert m["L2_hand_error"] == pytest.approx(
        math.sqrt(trapezoid_mean_square(t, norms(s["hand"][:, :2] - s["intention"]))), rel=1e-10)
    assert m["interaction_force_rms"] == pytest.approx(math.sqrt(sum(v * v for v in norms(s["f_m"])) / n), rel=1e-12)
    lam = s["lam"]
    assert m["lambda_mean"] == pytest.approx(sum(lam[k] for k in late) / len(late), rel=1e-12)
    assert m["lambda_error_rms"] == pytest.approx(
        math.sqrt(sum((lam[k] - lambda_d) ** 2 for k in late) / len(late)), rel=1e-12)
    assert m["lambda_error_final"] == pytest.approx(sum(abs(lam[k] - lambda_d) for k in last) / len(last), rel=1e-12)
    assert m["contact_fraction"] == pytest.approx(sum(c > 0.5 for c in s["contact"]) / n, rel=1e-12)
    assert m["e1_max"] == pytest.approx(max(norms(s["e1"])), rel=1e-12)
    assert m["e2_max"] == pytest.approx(max(norms(s["e2"])), rel=1e-12)
    assert m["tilt_max"] == pytest.approx(max(norms(s["constraint"][:, 1:])), rel=1e-12)
    assert m["safe_mode"] == s["safe"].max()
    assert m["safe_mode_at"] == pytest.approx(t[s["start"]], abs=1e-12)
    assert m["K_hat_final"] == s["K"][-1].tolist() and m["B_hat_final"] == s["B"][-1].tolist()
    assert m["K_hat_change"] == pytest.approx((s["K"][-1] - s["K"][0]).tolist(), rel=1e-12)
    # Figs. 2-4's range of K^ over the run, per axis (x, y), not per sample
    assert m["K_hat_min"] == [min(s["K"][:, j]) for j in range(2)]
    assert m["K_hat_max"] == [max(s["K"][:, j]) for j in range(2)]


@pytest.mark.parametrize("step", [0.125, 0.25])
def test_the_force_loop_windows_hold_their_edge_samples(step):
    """On a time grid that binary floating point holds exactly, the sample at t = 1 s (the
    first after the start-up left out) and the one exactly 2 s before the end are inside."""
    trace, _, s = signed_trace(11)
    trace.step_size = step
    t = trace.time
    m = metrics_b.run_metrics(trace, {"human_left": {"path_centre": [0.0, 0.0]}}, {"path_centre": [0.0, 0.0]},
                              lambda_d=-2.0)
    lam = s["lam"]
    late = [k for k in range(t.size) if t[k] >= 1.0]
    last = [k for k in range(t.size) if t[k] >= t[-1] - 2.0]
    assert late[0] == round(1.0 / step) and len(last) == round(2.0 / step) + 1
    assert m["lambda_mean"] == pytest.approx(sum(lam[k] for k in late) / len(late), rel=1e-12)
    assert m["lambda_error_final"] == pytest.approx(sum(abs(lam[k] + 2.0) for k in last) / len(last), rel=1e-12)


def test_a_run_that_never_entered_safe_mode_has_no_safe_mode_time():
    trace, _, _, _, _ = synthetic_trace(n=2001)
    m = metrics_b.run_metrics(trace, {"human_left": {"path_centre": [0.0, 0.0]}}, {"path_centre": [0.0, 0.0]})
    assert m["safe_mode"] == 0.0 and m["safe_mode_at"] is None


def test_a_singular_partition_gives_nan_joints_not_an_exception():
    """dh/dq2 singular (safe modes 3 and 4): the joint image of e1 is undefined there."""
    trace, _, _, _, _ = synthetic_trace(n=2001)
    cols = [i for i, c in enumerate(trace.columns) if c.startswith("plant.constraint_jacobian")]
    trace.data[1000:, cols] = 0.0
    J1 = metrics_b.task_jacobians(trace)
    assert np.isfinite(J1[:1000]).all() and np.isnan(J1[1000:]).all()
    m = metrics_b.run_metrics(trace, {"human_left": {"path_centre": [0.0, 0.0]}}, {"path_centre": [0.0, 0.0]})
    assert math.isnan(m["joints"]["shoulder"]["L2_e"])


@SETTINGS
@given(values=st.lists(st.floats(-5, 5), min_size=8, max_size=8), subjects=st.integers(1, 4))
def test_mean_over_averages_each_joint_index_over_the_subjects(values, subjects):
    runs = {f"s{i}": {"joints": {j: {"L2_e": values[i] + k, "U_m": -values[i] * (k + 1)}
                                 for k, j in enumerate(metrics_b.JOINTS)}} for i in range(subjects)}
    out = metrics_b.mean_over(runs)
    for k, j in enumerate(metrics_b.JOINTS):
        assert out[j]["L2_e"] == pytest.approx(sum(values[i] + k for i in range(subjects)) / subjects, abs=1e-12)
        assert out[j]["U_m"] == pytest.approx(sum(-values[i] * (k + 1) for i in range(subjects)) / subjects,
                                              abs=1e-12)
