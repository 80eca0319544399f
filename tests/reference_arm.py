"""An independent monolithic model of exo_arm: pinocchio's ABA for the arm, plus
the cuff spring-damper, the hand point mass, friction, end stops, torque saturation
and the force sensor's first-order lag, written from the equations in the FMU's
documentation (fmus/exo_arm/doc.html, README.md):

    M q'' + C q' + G = sat(tau) - tau_f(q') + tau_stop(q, q') + J^T f_c
    tau_f = viscous q' + coulomb tanh(q' / friction_velocity)        (after the clamp)
    tau_stop = max(0, k (q_min - q) - d q') below q_min, min(0, -k (q - q_max) - d q')
               above q_max, 0 between: the stop only pushes out
    f_sensor = lag(f_c): f_s' = (f_c - f_s) / sensor_lag when sensor_lag > 0

The state is [q, q', x_hand, x_hand'] (+ f_s with a lag). The parameter values are read
from the FMU's variable table (its defaults), not from the C code.

The right-hand side is not smooth where a stop engages or its damping term changes sign;
``stop_events`` gives those switching surfaces, for an integrator that must stop there."""
from __future__ import annotations

import numpy as np
import pinocchio as pin
from scipy.integrate import solve_ivp

from conftest import ROOT, fmugen, urdf_path


def defaults(variant: str) -> dict[str, np.ndarray]:
    model = fmugen.load_model(ROOT / "fmus" / "exo_arm" / "variables.toml", variant)
    return {v.name: np.array(v.start, dtype=float).reshape(v.dims or ()) for v in model.variables if v.start}


def joint_torque(p: dict, q, qd, tau_cmd):
    """The torque the joints get: the command clamped to tau_max, less viscous and smoothed
    Coulomb friction, plus the end stops' one-sided spring-dampers (the variable table's
    joint.* and limit_* values in p)."""
    tau = np.clip(tau_cmd, -p["joint.tau_max"], p["joint.tau_max"])
    tau = tau - p["joint.viscous"] * qd - p["joint.coulomb"] * np.tanh(qd / p["friction_velocity"])
    k, d = p["limit_stiffness"], p["limit_damping"]
    below, above = q < p["joint.q_min"], q > p["joint.q_max"]
    tau = tau + np.where(below, np.maximum(0, k * (p["joint.q_min"] - q) - d * qd), 0.0)
    return tau + np.where(above, np.minimum(0, -k * (q - p["joint.q_max"]) - d * qd), 0.0)


def solve_with_events(ref, s, t0, t1, tau, u, events):
    """DOP853 of ref.rhs over [t0, t1] with tau and u held, restarted just past every event
    (a switch of a piecewise formula: an end stop, a contact), so that no step straddles one."""
    t = t0
    while t < t1 - 1e-15:
        sol = solve_ivp(lambda _t, z: ref.rhs(z, tau, u), (t, t1), s, method="DOP853", rtol=1e-10, atol=1e-12,
                        events=events)
        s, t = sol.y[:, -1], sol.t[-1]
        if sol.status == 1:  # an event: step just past it, so that it does not fire again at once
            ts = min(t + 1e-12, t1)
            s = s + (ts - t) * ref.rhs(s, tau, u)
            t = ts
    return s


class ReferenceArm:
    def __init__(self, variant: str, overrides: dict | None = None):
        self.p = defaults(variant)
        self.p.update({k: np.asarray(v, dtype=float) for k, v in (overrides or {}).items()})
        self.model = pin.buildModelFromUrdf(str(urdf_path(variant)))
        self.model.gravity.linear = self.p["gravity"]
        self.data = self.model.createData()
        self.n = self.model.nq
        self.m = 2 if variant == "exo_arm" else 3
        self.frame = self.model.getFrameId("cuff", pin.BODY)
        self.tip = self.model.frames[self.frame].placement.translation.copy()
        self.lag = float(self.p.get("sensor_lag", 0.0))

    def ee(self, q, qd):
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        J = pin.computeFrameJacobian(self.model, self.data, q, self.frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        return self.data.oMf[self.frame].translation.copy(), J

    def initial_state(self):
        q0, qd0 = self.p["joint.q0"], self.p["joint.qd0"]
        pe, J = self.ee(q0, qd0)
        xh = pe[: self.m] + self.p["hand_offset0"]
        xdh = (J @ qd0)[: self.m]
        s = np.concatenate([q0, qd0, xh, xdh])
        if self.lag > 0:  # the lag starts at the cuff force, so that the sensor starts at rest
            s = np.concatenate([s, self.cuff_force(s)])
        return s

    def sensor(self, s):
        """f_sensor without bias or noise: the lagged state, or the cuff force itself."""
        n, m = self.n, self.m
        return s[2 * n + 2 * m:] if self.lag > 0 else self.cuff_force(s)

    def stop_events(self):
        """Functions g(t, s) that cross zero where the stop torque's formula switches:
        at each limit, and where k * penetration - d q' changes sign inside a stop."""
        p, n = self.p, self.n
        k, d = p["limit_stiffness"], p["limit_damping"]
        events = []
        for i in range(n):
            lo, hi = p["joint.q_min"][i], p["joint.q_max"][i]
            events += [lambda t, s, i=i, lo=lo: s[i] - lo, lambda t, s, i=i, hi=hi: s[i] - hi,
                       lambda t, s, i=i, lo=lo: k * (lo - s[i]) - d * s[n + i] if s[i] < lo else 1.0,
                       lambda t, s, i=i, hi=hi: -k * (s[i] - hi) - d * s[n + i] if s[i] > hi else -1.0]
        for e in events:
            e.terminal = True
        return events

    def cuff_force(self, s):
        """Force of the hand on the end effector (the FMU's documented convention).
        Leaves the kinematics of q in self.data for the caller."""
        n, m = self.n, self.m
        q, qd, xh, xdh = s[:n], s[n:2 * n], s[2 * n:2 * n + m], s[2 * n + m:2 * n + 2 * m]
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacement(self.model, self.data, self.frame)
        J = pin.getFrameJacobian(self.model, self.data, self.frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        pe = self.data.oMf[self.frame].translation
        xd = J @ qd
        return self.p["cuff_stiffness"] * (xh - pe[:m]) + self.p["cuff_damping"] * (xdh - xd[:m])

    def rhs(self, s, tau_cmd, u):
        p, n, m = self.p, self.n, self.m
        q, qd = s[:n], s[n:2 * n]
        f_cuff = self.cuff_force(s)
        tau = joint_torque(p, q, qd, tau_cmd)
        f3 = np.zeros(3)
        f3[:m] = f_cuff
        R = self.data.oMi[n].rotation
        fl = R.T @ f3
        fext = [pin.Force.Zero() for _ in range(self.model.njoints)]
        fext[n] = pin.Force(fl, np.cross(self.tip, fl))
        qdd = pin.aba(self.model, self.data, q, qd, tau, fext)
        xddh = (u - f_cuff) / p["hand_mass"] + p["gravity"][:m]
        out = [qd, qdd, s[2 * n + m:2 * n + 2 * m], xddh]
        if self.lag > 0:
            out.append((f_cuff - s[2 * n + 2 * m:]) / self.lag)
        return np.concatenate(out)
