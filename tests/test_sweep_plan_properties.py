"""The sweep's plan (orchestrator/sweep/spec.py and plan.py) on random inputs: a value with a ``round``
step goes to the *nearest* point of the grid (not merely onto it: rounding down or up
would also land on the grid), linear setters and Monte Carlo draws take that rounding, a
draw stays inside its truncation and follows its inverse CDF, and a run's key is the same
for the same run however its tables are ordered and differs for any change."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from orchestrator.sweep import plan, spec

SETTINGS = settings(max_examples=100, deadline=None)
steps = st.sampled_from([1e-3, 0.005, 0.01, 0.25, 0.5, 1.0, 2.0, 10.0])
values = st.floats(-1e4, 1e4, allow_nan=False)


def nearest_grid_point(x, step):
    """The multiple of `step` closest to x, by comparing the two neighbours."""
    below = math.floor(x / step) * step
    above = below + step
    return below if abs(x - below) <= abs(above - x) else above


def off_tie(x, step):
    """x is not (to rounding error) half-way between two grid points, where either is nearest."""
    frac = (x / step) % 1.0
    return abs(frac - 0.5) > 1e-6


@SETTINGS
@given(x=values, step=steps)
def test_rounding_goes_to_the_nearest_grid_point(x, step):
    if not off_tie(x, step):
        return
    got = spec.rounded(x, step)
    assert got == pytest.approx(nearest_grid_point(x, step), rel=1e-11, abs=1e-11)
    assert abs(got - x) <= step / 2 * (1 + 1e-9)
    assert round(got / step) == pytest.approx(got / step, abs=1e-6)   # on the grid too


def test_rounding_of_values_just_either_side_of_a_half_step():
    assert spec.rounded(0.1234, 0.001) == 0.123 and spec.rounded(0.1236, 0.001) == 0.124
    assert spec.rounded(-0.1236, 0.001) == -0.124 and spec.rounded(7.49, 1.0) == 7.0
    assert spec.rounded(7.51, 1.0) == 8.0 and spec.rounded(0.3, None) == 0.3


@SETTINGS
@given(base=values, slope=st.floats(-10, 10), x=st.floats(-100, 100), step=st.one_of(st.none(), steps))
def test_a_linear_setter_rounds_base_plus_slope_x_to_the_nearest_point(base, slope, x, step):
    exact = base + slope * x
    if step is not None and not off_tie(exact, step):
        return
    want = exact if step is None else nearest_grid_point(exact, step)
    one = spec.Setter("p", "f", "linear", (base, slope, step))
    assert one.value(x) == pytest.approx(want, rel=1e-11, abs=1e-9)
    vector = spec.Setter("p", "f", "linear", ([base, -base], [slope, 2 * slope], step))
    ex2 = -base + 2 * slope * x
    if step is not None and not off_tie(ex2, step):
        return
    want2 = ex2 if step is None else nearest_grid_point(ex2, step)
    assert vector.value(x) == pytest.approx([want, want2], rel=1e-11, abs=1e-9)


def test_value_and_zip_setters_pass_the_axis_value_and_a_copy_of_the_zipped_one():
    assert spec.Setter("p", "f", "value").value(0.7) == 0.7
    zipped = spec.Setter("p", "f", "zip", [[1, 2], [3, 4]])
    got = zipped.value(10.0, 1)
    assert got == [3, 4]
    got.append(5)                          # the plan's own data is not shared with a run
    assert zipped.data[1] == [3, 4]


@SETTINGS
@given(lo=st.floats(-50, 50), width=st.floats(0.5, 100), step=st.one_of(st.none(), st.sampled_from([0.01, 0.1, 1.0])),
       seed=st.integers(0, 2**32 - 1))
def test_a_uniform_draw_is_its_inverse_cdf_inside_the_bounds_and_rounded_to_the_nearest(lo, width, step, seed):
    """uniform(lo, hi) truncated to [lo', hi'] inside it: x = lo' + u (hi' - lo'), rounded."""
    hi = lo + width
    t_lo, t_hi = lo + 0.1 * width, hi - 0.2 * width
    draw = spec.Draw("d", "uniform", {"lo": lo, "hi": hi}, t_lo, t_hi, step, (), "monte_carlo.draws.d")
    u = np.random.default_rng(seed).random(50)
    got = draw.sample(u)
    exact = t_lo + u * (t_hi - t_lo)
    for g, e in zip(got, exact):
        if step is None:
            assert g == pytest.approx(e, rel=1e-9, abs=1e-9)
        elif off_tie(e, step):
            assert g == pytest.approx(nearest_grid_point(e, step), rel=1e-11, abs=1e-9)
    slack = 0 if step is None else step / 2 + 1e-9
    assert (got >= t_lo - slack).all() and (got <= t_hi + slack).all()


def test_a_normal_draw_is_truncated_to_its_bounds():
    draw = spec.Draw("d", "normal", {"mean": 0.0, "sd": 1.0}, -0.5, 2.0, None, (), "f")
    got = draw.sample(np.linspace(0.0, 1.0, 201))
    assert got[0] == pytest.approx(-0.5, abs=1e-9) and got[-1] == pytest.approx(2.0, abs=1e-9)
    assert (np.diff(got) > 0).all()                           # monotone in u: an inverse CDF
    from scipy.stats import norm
    a, b = norm.cdf(-0.5), norm.cdf(2.0)
    assert got[100] == pytest.approx(norm.ppf(a + 0.5 * (b - a)), rel=1e-12)  # the truncated median


@SETTINGS
@given(raw=st.dictionaries(st.sampled_from("abcdef"), st.one_of(st.integers(), st.floats(allow_nan=False,
                                                                                          allow_infinity=False),
                                                                 st.text(max_size=4)), min_size=2),
       seed=st.integers(0, 1000))
def test_a_run_key_ignores_the_tables_order_and_sees_any_change(raw, seed):
    rng = np.random.default_rng(seed)
    keys = list(raw)
    shuffled = {k: raw[k] for k in rng.permutation(keys)}
    args = ("nominal", {"arm": "{guid-1}"}, "abc123")
    key = plan.run_key(raw, *args)
    assert plan.run_key(shuffled, *args) == key and len(key) == 24
    changed = dict(raw)
    changed[keys[0]] = [raw[keys[0]]]
    assert plan.run_key(changed, *args) != key
    assert plan.run_key(raw, "paper", *args[1:]) != key
    assert plan.run_key(raw, args[0], {"arm": "{guid-2}"}, args[2]) != key
    assert plan.run_key(raw, *args[:2], "abc124") != key
    assert plan.run_key(raw, *args, {"subject1": {"K": 1.0}}) != key


def test_canonical_text_refuses_nan():
    with pytest.raises(ValueError):
        plan.canonical({"x": float("nan")})
    assert plan.canonical({"b": 1, "a": [1.5, "é"]}) == '{"a":[1.5,"\\u00e9"],"b":1}'
