"""The papers' performance indices, as pure functions of sampled signals.

Definitions (docs/papers.md, "Metrics"): for a signal sampled at times t with ``T = t[-1] - t[0]``,
- ``L2[e] = sqrt(1/T * integral |e|^2 dt)`` (trapezoidal rule), |.| the Euclidean norm;
- ``L2[tau]`` the same for the joint torques;
- ``e_F = max |e|`` over the last 2 s;
- ``U_m = max |tau|`` (Euclidean norm over the joints);
- ``D`` the mean force-estimation error |f_hat - f_sensor| (paper B, Table I), with
  ``f_hat`` the estimator's prediction of the sensor reading in its own convention.
"""
from __future__ import annotations

import numpy as np


def _norm(signal: np.ndarray) -> np.ndarray:
    signal = np.asarray(signal, dtype=float)
    return np.abs(signal) if signal.ndim == 1 else np.linalg.norm(signal, axis=1)


def l2(time: np.ndarray, signal: np.ndarray) -> float:
    """sqrt(1/T integral |signal|^2 dt), trapezoidal."""
    time = np.asarray(time, dtype=float)
    span = time[-1] - time[0]
    if not span > 0:
        raise ValueError("L2 needs a time span > 0")
    return float(np.sqrt(np.trapezoid(_norm(signal) ** 2, time) / span))


def final_error(time: np.ndarray, signal: np.ndarray, window: float = 2.0) -> float:
    """max |signal| over the last `window` seconds."""
    time = np.asarray(time, dtype=float)
    return float(np.max(_norm(signal)[time >= time[-1] - window - 1e-12]))


def peak(signal: np.ndarray) -> float:
    return float(np.max(_norm(signal)))


def rms(signal: np.ndarray) -> float:
    return float(np.sqrt(np.mean(_norm(signal) ** 2)))


def mean_abs(signal: np.ndarray) -> float:
    return float(np.mean(_norm(signal)))


def arm_metrics(time, x, target, x_ref, tau, f_sensor, region, violation, f_hat=None, z=None,
                barrier_margin=None) -> dict[str, float]:
    """Every index of one arm.

    Parameters
    ----------
    time, x, target, x_ref, tau, f_sensor : sampled signals (rows per sample)
    region : the controller's region flag, paper A's omega (0 = human region, 1 = robot region)
    violation : the controller's barrier-violation flag
    f_hat : the estimator's prediction of f_sensor (same sign convention), if one runs
    z, barrier_margin : the controller's tracking error and distance to the barrier
        (r_safe - |z|), to report how much of the barrier a run used
    """
    h = float(time[1] - time[0])
    e = np.asarray(x) - np.asarray(target)
    robot = np.asarray(region) >= 0.5
    out = {
        "L2_e": l2(time, e),
        "L2_e_ref": l2(time, np.asarray(x) - np.asarray(x_ref)),
        "L2_tau": l2(time, tau),
        "e_F": final_error(time, e),
        "U_m": peak(tau),
        "time_in_human_region": float(np.count_nonzero(~robot[:-1]) * h),
        "fraction_in_human_region": float(np.mean(~robot)),
        "fraction_in_robot_region": float(np.mean(robot)),
        "region_switches": int(np.count_nonzero(np.diff(robot.astype(np.int8)))),  # how often omega switches
        "barrier_violations": int(np.count_nonzero(np.asarray(violation) > 0.5)),
        "rms_force": rms(f_sensor),
    }
    if barrier_margin is not None:
        margin = np.asarray(barrier_margin, dtype=float)
        out["fraction_past_r_safe"] = float(np.mean(margin < 0))
        out["min_barrier_margin"] = float(margin.min())
        if z is not None:
            dist = _norm(z)
            r_safe = float(np.median(margin + dist))  # the margin is r_safe - |z| at every sample
            out["barrier_used"] = float(dist.max() / r_safe) if r_safe > 0 else float("nan")
    if f_hat is not None:
        # paper B, Table I: D = (1/N) sum |F_m - F^_m|; f_hat predicts f_sensor in its own convention
        out["D"] = mean_abs(np.asarray(f_hat) - np.asarray(f_sensor))
    return out


COUNTS = ("barrier_violations", "region_switches")  # summed over arms, not averaged


def average(per_arm: dict[str, dict[str, float]]) -> dict[str, float]:
    """The mean of each index over the arms (the counts summed)."""
    keys = set.intersection(*(set(m) for m in per_arm.values()))
    out = {}
    for k in sorted(keys):
        values = [m[k] for m in per_arm.values()]
        out[k] = int(sum(values)) if k in COUNTS else float(np.mean(values))
    return out
