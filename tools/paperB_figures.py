"""The figures of docs/paperB-plant.md, and the plant check's run.

    .venv/bin/python tools/paperB_figures.py      # writes docs/paperB-geometry.png, docs/paperB-plant-check.png

- the geometry: both arms of exo_dual at joint.q0 (the reference man of exo_arm), the
  board with the drawn circle, the pen, and the arms over the whole circle;
- the plant check (scenarios/paperB/plant_check.toml): the joint PD law presses the pen
  into the board and the contact force lambda settles at paper B's lambda_d = -2 N.
  :func:`run_plant_check` is also what tests/test_exo_dual_plant_check.py runs.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))  # the orchestrator, also from a checkout that is not installed
from orchestrator.experiments.paper_b.metrics import LAMBDA_D  # noqa: E402  (paper B Sec. VI)
SCENARIO = ROOT / "scenarios" / "paperB" / "plant_check.toml"
STEP = 1e-3


class Arms:
    """exo_dual's two arms from its URDFs (pinocchio), for the PD law's model terms."""

    def __init__(self):
        import pinocchio as pin
        sys.path.insert(0, str(ROOT / "fmus" / "common"))
        import fmugen
        table = ROOT / "fmus" / "exo_arm" / "variables.toml"
        variant = fmugen.read_table(table)["variants"]["exo_dual"]
        model = fmugen.load_model(table, "exo_dual")
        self.p = {v.name: np.array(v.start, dtype=float).reshape(v.dims or ()) for v in model.variables if v.start}
        self.pin = pin
        self.L = pin.buildModelFromUrdf(str(ROOT / "fmus" / "exo_arm" / variant["urdf_left"]))
        self.R = pin.buildModelFromUrdf(str(ROOT / "fmus" / "exo_arm" / variant["urdf_right"]))
        self.dL, self.dR = self.L.createData(), self.R.createData()
        self.nA = self.L.nq
        self.pen = self.L.getFrameId("pen_tip", pin.BODY)
        self.board = self.R.getFrameId("board", pin.BODY)
        self.cuffs = (self.L.getFrameId("cuff", pin.BODY), self.R.getFrameId("cuff", pin.BODY))

    def gravity(self, q):
        """G(q) of both arms plus the hands' weight on the cuffs, -J_cuff^T m_h g."""
        pin, nA = self.pin, self.nA
        g = self.p["gravity"] * self.p["hand_mass"]
        out = []
        for model, data, qq, fid in ((self.L, self.dL, q[:nA], self.cuffs[0]), (self.R, self.dR, q[nA:], self.cuffs[1])):
            J = pin.computeFrameJacobian(model, data, qq, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            out.append(pin.computeGeneralizedGravity(model, data, qq) - J.T @ g)
        return np.concatenate(out)

    def inertia_diagonal(self, q):
        pin, nA = self.pin, self.nA
        return np.concatenate([np.diag(pin.crba(self.L, self.dL, q[:nA])), np.diag(pin.crba(self.R, self.dR, q[nA:]))])

    def pen_and_board(self, q):
        pin, nA = self.pin, self.nA
        pin.framesForwardKinematics(self.L, self.dL, q[:nA])
        pin.framesForwardKinematics(self.R, self.dR, q[nA:])
        return self.dL.oMf[self.pen], self.dR.oMf[self.board]

    def left_ik(self, target, q):
        pin = self.pin
        q = q.copy()
        for _ in range(50):
            pin.framesForwardKinematics(self.L, self.dL, q)
            err = target - self.dL.oMf[self.pen].translation
            if np.max(np.abs(err)) < 1e-13:
                return q
            J = pin.computeFrameJacobian(self.L, self.dL, q, self.pen, pin.LOCAL_WORLD_ALIGNED)[:3]
            q = q + np.linalg.solve(J, err)
        raise RuntimeError("left-arm inverse kinematics did not converge")


def pd_law(arms: Arms, lam=LAMBDA_D, omega=(20.0, 40.0), zeta=0.8, scale=1.0):
    """The scenario's joint PD law: gains on each joint's inertia at q0, the left
    reference pressing the pen d_ref into the board for a contact force lam (d_ref from
    the compliance along the normal, times `scale`)."""
    pin, p, nA = arms.pin, arms.p, arms.nA
    q0 = p["joint.q0"]
    w = np.array([omega[0]] * nA + [omega[1]] * (len(q0) - nA))
    inertia = arms.inertia_diagonal(q0)
    kp, kd = inertia * w**2, inertia * 2 * zeta * w
    pen, board = arms.pen_and_board(q0)
    n = board.rotation[:, 2]
    Jt = pin.computeFrameJacobian(arms.L, arms.dL, q0[:nA], arms.pen, pin.LOCAL_WORLD_ALIGNED)[:3]
    # the board's point under the tip, on the right arm's last body
    Jb6 = pin.computeFrameJacobian(arms.R, arms.dR, q0[nA:], arms.board, pin.LOCAL_WORLD_ALIGNED)
    Jb = Jb6[:3] - pin.skew(pen.translation - board.translation) @ Jb6[3:]
    # the pen's and the board's PD compliance and the contact's, in series along the normal
    # (the tip free sideways; the humans' hold and the friction make the true one stiffer)
    compliance = (n @ Jt @ np.diag(1.0 / kp[:nA]) @ Jt.T @ n + n @ Jb @ np.diag(1.0 / kp[nA:]) @ Jb.T @ n +
                  1.0 / p["contact_stiffness"])
    k_tip = 1.0 / compliance
    d_ref = -lam / k_tip * scale
    q_ref = q0.copy()
    q_ref[:nA] = arms.left_ik(pen.translation - d_ref * n, q0[:nA])

    def law(q, qd):
        return arms.gravity(q) + kp * (q_ref - q) - kd * qd
    law.d_ref, law.k_tip = d_ref, k_tip
    return law


def run_plant_check(t_end=None):
    """The plant check, calibrated once: a first 0.6 s run with d_ref from the compliance
    estimate gives lambda_1; the run proper scales d_ref by lambda_d / lambda_1 (lambda is
    about proportional to d_ref, and the estimate misses the humans' hold)."""
    first = _run(0.6, 1.0)
    scale = LAMBDA_D / first["lambda_n"][-1]
    out = _run(t_end, scale)
    out["scale"] = scale
    return out


def _run(t_end, scale):
    """The scenario's FMUs through the engine's loader and wiring, stepped at 1 ms (every
    input read from the outputs at t_k, as the engine's Jacobi master: no output here
    depends directly on an input it is wired to), the PD law between the steps."""
    from orchestrator.cosim import graph, scenario as scenarios
    sc = scenarios.load(SCENARIO)
    system = graph.build(sc)
    arms = Arms()
    law = pd_law(arms, scale=scale)
    try:
        comps = system.components
        for c in comps.values():
            c.initialize(0.0)
        links = [(comps[s].resolve([o]), comps[d].resolve([i]), d) for s, o, d, i in system.connections]
        plant = comps["plant"]
        tau_h = plant.resolve([f"tau[{i + 1}]" for i in range(5)])
        state_h = plant.resolve([f"q[{i + 1}]" for i in range(5)] + [f"qd[{i + 1}]" for i in range(5)])
        rec_names = ["lambda_n", "board_force[3]", "x_co[3]", "contact", "f_tangential[1]", "f_tangential[2]"]
        rec_h = plant.resolve(rec_names)
        rows, times = [], []
        steps = int(round((t_end or sc.stop_time) / STEP))
        for k in range(steps):
            t = k * STEP
            values = [(comps[src_name].get_outputs(s), d, dh) for (s, dh, d), src_name in
                      zip(links, [c[0] for c in system.connections])]
            y = plant.get_outputs(state_h)
            for v, d, dh in values:
                comps[d].set_inputs(dh, v)
            plant.set_inputs(tau_h, law(y[:5], y[5:]))
            for name in system.order:
                comps[name].step(t, STEP)
            rows.append(plant.get_outputs(rec_h))
            times.append(t + STEP)
        out = {name: np.array(rows)[:, j] for j, name in enumerate(rec_names)}
        out["t"], out["d_ref"], out["k_tip"] = np.array(times), law.d_ref, law.k_tip
        return out
    finally:
        system.terminate()


# ---------------------------------------------------------------- figures
def geometry_figure(path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pinocchio as pin
    sys.path.insert(0, str(ROOT / "tools"))
    import paperb_plant as plant
    ref = plant.build(plant.REFERENCE)
    task = plant.Task(ref)
    q0 = plant.reference_q0()
    circle_q = plant.circle_joints(task, q0, samples=12)

    def arm_points(q):
        pin.framesForwardKinematics(task.L, task.dL, q[:task.nA])
        pin.framesForwardKinematics(task.R, task.dR, q[task.nA:])
        left = [task.dL.oMi[i].translation for i in range(1, task.L.njoints)]
        left += [task.dL.oMf[task.cuffL].translation, task.dL.oMf[task.pen].translation]
        right = [task.dR.oMi[i].translation for i in range(1, task.R.njoints)]
        right += [task.dR.oMf[task.cuffR].translation]
        return np.array(left), np.array(right), task.dR.oMf[task.board]

    fig = plt.figure(figsize=(12, 5.2))
    views = [(fig.add_subplot(1, 2, 1, projection="3d"), (22, -58), "at joint.q0"),
             (fig.add_subplot(1, 2, 2, projection="3d"), (88, -90), "from above, over the whole circle")]
    w = ref.lengths["shoulder_width"]
    for ax, (elev, azim), title in views:
        for q, alpha in [(q0, 1.0)] + ([(q, 0.25) for q in circle_q] if ax is views[1][0] else []):
            left, right, board = arm_points(q)
            ax.plot(*np.vstack([[0, w / 2, 0], left[:-1]]).T, "-o", color="tab:blue", ms=3, alpha=alpha,
                    label="left arm (manipulator I, 3 joints)" if alpha == 1 else None)
            ax.plot(*left[-2:].T, "-", color="k", lw=2.5, alpha=alpha, label="pen" if alpha == 1 else None)
            ax.plot(*np.vstack([[0, -w / 2, 0], right]).T, "-o", color="tab:red", ms=3, alpha=alpha,
                    label="right arm (manipulator II, 2 joints; upper arm locked)" if alpha == 1 else None)
            phi = np.linspace(0, 2 * np.pi, 100)
            disc = np.array([board.act(np.array([plant.BOARD["radius"] * math.cos(a),
                                                 plant.BOARD["radius"] * math.sin(a), 0.0])) for a in phi])
            drawn = np.array([board.act(np.array([plant.PATH["centre"][0] + plant.PATH["radius"] * math.cos(a),
                                                 plant.PATH["centre"][1] + plant.PATH["radius"] * math.sin(a), 0.0]))
                             for a in phi])
            if alpha == 1:
                ax.plot(*disc.T, color="tab:brown", label="board (0.30 m disc)")
                ax.plot(*drawn.T, "--", color="tab:green", label="drawn circle (r = 0.05 m)")
        ax.plot([0, 0], [-w / 2, w / 2], [0, 0], color="gray", lw=4, alpha=0.5, label="shoulders")
        ax.plot([0, 0], [0, 0], [0, -0.5], color="gray", lw=4, alpha=0.3)
        ax.set_xlabel("x forward (m)")
        ax.set_ylabel("y left (m)")
        ax.set_zlabel("z up (m)")
        ax.set_xlim(-0.05, 0.55)
        ax.set_ylim(-0.3, 0.3)
        ax.set_zlim(-0.55, 0.05)
        ax.set_box_aspect((0.6, 0.6, 0.6))
        ax.view_init(elev=elev, azim=azim)
        ax.set_title(title)
    views[0][0].legend(loc="upper left", fontsize=7)
    fig.suptitle("exo_dual: the reference man (1.75 m, 75 kg), base frame at the shoulders' midpoint")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plant_check_figure(path: Path, run: dict) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    t = run["t"]
    axes[0].plot(t, run["lambda_n"], label="lambda (contact, on the board)")
    axes[0].plot(t, run["board_force[3]"], "--", label="right arm's force sensor, normal")
    axes[0].axhline(LAMBDA_D, color="k", lw=0.8, ls=":", label="lambda_d = -2 N (paper B)")
    axes[0].set_ylabel("N")
    axes[0].legend(fontsize=8)
    axes[0].set_title("plant check: joint PD pressing the pen on the board (scenarios/paperB/plant_check.toml)")
    axes[1].plot(t, -1e3 * run["x_co[3]"], label="penetration (mm)")
    axes[1].set_ylabel("mm")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    geometry_figure(ROOT / "docs" / "paperB-geometry.png")
    run = run_plant_check()
    plant_check_figure(ROOT / "docs" / "paperB-plant-check.png", run)
    tail = run["lambda_n"][run["t"] > 1.0]
    print(f"plant check: d_ref = {1e3 * run['d_ref']:.3f} mm (the estimate x {run['scale']:.3f}), lambda over "
          f"the last 2 s {tail.min():.4f} .. {tail.max():.4f} N")
