"""Paper B's indices from one run's trace (the signals of ``RECORD``).

- Table II, per joint of the drawing arm (q_1: shoulder flexion, elbow): L2(e), e_F (the
  largest |e| in the last 2 s), L2(U) and U_m, with e the joint error against the
  desired trajectory, e = J_1^-1 e_1 (e_1 = X_1 - X_1d on the board plane, J_1 = Jt A of
  the partition, at each sample: the joint-space image of the task error; paper B's
  Fig. 9 shows the joints against the estimated intention), and U the joint torque.
- ``L2_hand_error``: the drawing hand against the subject's own intention X_e (world x, y;
  known here, not in the paper): how well the pair follows the human.
- Table I: D = (1/N) sum_i |F_m(i) - F^_m(i)|, F_m the left cuff's force on the board
  plane (the estimator's input) and F^_m its estimate.
- The force loop: lambda against lambda_d after the first second.
- Fig. 10: the completion time, when the pen comes within 5 mm of the circle's end point
  after the subject's intention has reached it."""
from __future__ import annotations

import numpy as np

from ..metrics import final_error, l2, peak

JOINTS = {"shoulder": 0, "elbow": 1}  # q_1 = (q[2], q[3]): the drawing arm's shoulder flexion and elbow
IDX1, IDX2 = [1, 2], [0, 3, 4]
SETTLE = 1.0        # s: the force loop's start-up is left out of its statistics
LAMBDA_D = -2.0     # N, paper B Sec. VI (blf_dual's default lambda_d)
DONE_RADIUS = 0.005  # m: the pen is at the end point

RECORD = ["plant.q", "plant.x_hand", "plant.x_co", "plant.lambda_n", "plant.contact", "plant.constraint", "plant.path_error",
          "plant.f_sensor_board", "plant.constraint_jacobian", "plant.task_jacobian", "ctrl.tau", "ctrl.e1",
          "ctrl.e2", "ctrl.tau_f", "ctrl.c_hat", "ctrl.safe_mode", "estimator.t_hat", "estimator.K_hat",
          "estimator.B_hat", "estimator.Xi_hat", "estimator.f_hat", "human_left.intention", "human_left.F_d"]


def task_jacobians(trace) -> np.ndarray:
    """J_1 = Jt A per sample (rows, 2, 2), A from dh/dq as in Sec. IV."""
    Jh = trace["plant.constraint_jacobian"].reshape(-1, 3, 5)
    Jt = trace["plant.task_jacobian"].reshape(-1, 2, 5)
    A = np.zeros((Jh.shape[0], 5, 2))
    A[:, IDX1, :] = np.eye(2)
    A[:, IDX2, :] = -np.linalg.solve(Jh[:, :, IDX2], Jh[:, :, IDX1])
    return Jt @ A


def intended_tip(trace, subject: dict, plant: dict) -> np.ndarray:
    """Where the subject's intention is on the drawn circle: X_e's phase on its own circle
    (human_left's path_centre and path_phase0, world) at the same phase of exo_dual's
    drawn circle (board). Used for the lap's progress, not as an error."""
    human = subject["human_left"]
    xe = trace["human_left.intention"]
    phase = np.unwrap(np.arctan2(xe[:, 1] - human["path_centre"][1], xe[:, 0] - human["path_centre"][0]))
    phase = phase - human.get("path_phase0", 0.0)
    centre, radius = np.asarray(plant["path_centre"]), plant["path_radius"]
    return centre + radius * np.column_stack([np.cos(phase), np.sin(phase)])


def run_metrics(trace, subject: dict, plant: dict) -> dict:
    """Every index of one run (module docstring); `plant` is exo_dual's path parameters."""
    t = trace.time
    J1 = task_jacobians(trace)
    e_joint = np.linalg.solve(J1, trace["ctrl.e1"][:, :, None])[:, :, 0]
    X1 = trace["plant.x_co"][:, :2]
    X_int = intended_tip(trace, subject, plant)
    tau = trace["ctrl.tau"][:, IDX1]
    joints = {}
    for name, j in JOINTS.items():
        joints[name] = {"L2_e": l2(t, e_joint[:, j]), "e_F": final_error(t, e_joint[:, j]),
                        "L2_U": l2(t, tau[:, j]), "U_m": peak(tau[:, j])}
    F_m, F_hat = trace["plant.f_sensor_board"], trace["estimator.f_hat"]
    late = t >= SETTLE
    lam = trace["plant.lambda_n"]
    safe = trace["ctrl.safe_mode"]
    tilt = np.hypot(trace["plant.constraint[2]"], trace["plant.constraint[3]"])
    return {
        "joints": joints,
        "L2_hand_error": l2(t, trace["plant.x_hand"][:, :2] - trace["human_left.intention"]),
        "D": float(np.mean(np.hypot(*(F_m - F_hat).T))),
        "interaction_force_rms": float(np.sqrt(np.mean(np.sum(F_m ** 2, axis=1)))),
        "lambda_mean": float(np.mean(lam[late])),
        "lambda_error_rms": float(np.sqrt(np.mean((lam[late] - LAMBDA_D) ** 2))),
        "lambda_error_final": float(np.mean(np.abs(lam[t >= t[-1] - 2.0] - LAMBDA_D))),
        "contact_fraction": float(np.mean(trace["plant.contact"] > 0.5)),
        "e1_max": float(np.max(np.hypot(*trace["ctrl.e1"].T))),
        "e2_max": float(np.max(np.hypot(*trace["ctrl.e2"].T))),
        "tilt_max": float(np.max(tilt)),
        "safe_mode": float(safe.max()),
        "safe_mode_at": float(t[np.argmax(safe > 0)]) if safe.max() > 0 else None,
        "completion_time": completion_time(t, X1, X_int, plant),
        "intention_done_at": intention_done_at(t, X_int, plant),
        "K_hat_final": trace["estimator.K_hat"][-1].tolist(),
        "B_hat_final": trace["estimator.B_hat"][-1].tolist(),
        "K_hat_change": (trace["estimator.K_hat"][-1] - trace["estimator.K_hat"][0]).tolist(),
    }


def _end_point(plant: dict) -> np.ndarray:
    """The drawn circle's start and end point: its +x point on the board."""
    return np.asarray(plant["path_centre"]) + np.array([plant["path_radius"], 0.0])


def intention_done_at(t, X_int, plant) -> float | None:
    """When the subject's intention has gone round and is back at the end point."""
    travelled = np.cumsum(np.r_[0.0, np.hypot(*np.diff(X_int, axis=0).T)])
    lap = 2 * np.pi * plant["path_radius"]
    done = np.nonzero((travelled >= 0.99 * lap) & (np.hypot(*(X_int - _end_point(plant)).T) < 1e-3))[0]
    return float(t[done[0]]) if done.size else None


def completion_time(t, X1, X_int, plant) -> float | None:
    """When the pen reaches the end point (within DONE_RADIUS) in the second half of the
    subject's lap, the intention's own lap done or not."""
    lap = intention_done_at(t, X_int, plant)
    if lap is None:
        return None
    near = np.nonzero((t > 0.5 * lap) & (np.hypot(*(X1 - _end_point(plant)).T) < DONE_RADIUS))[0]
    return float(t[near[0]]) if near.size else None


def mean_over(runs: dict[str, dict]) -> dict:
    """The mean of every Table II index over subjects, per joint."""
    out = {}
    for joint in JOINTS:
        keys = next(iter(runs.values()))["joints"][joint]
        out[joint] = {k: float(np.mean([r["joints"][joint][k] for r in runs.values()])) for k in keys}
    return out
