"""The drawing task on each subject: the inverse kinematics of the pen on the circle, and
the exo_dual and human_hand tables of one subject."""
from __future__ import annotations

import math

import numpy as np

from .data import PATH, PATH_START, REFERENCE, RIGHT_ELBOW0
from .geometry import Geometry, build
from .humans import human_tables
from .urdf import urdf_left, urdf_right


# ---------------------------------------------------------------- the task on each subject
def mounts(ref: Geometry):
    """The reference man's pen and board mounts, as offsets from the cuff points."""
    return (ref.pen_xyz - ref.left_cuff, ref.pen_rpy), (ref.board_xyz - ref.right_cuff, ref.board_rpy)


class Task:
    """Pinocchio models of one subject's two arms, and the drawing task's kinematics."""

    def __init__(self, geo: Geometry):
        import pinocchio as pin
        self.pin, self.geo = pin, geo
        self.L, self.R = pin.buildModelFromXML(urdf_left(geo)), pin.buildModelFromXML(urdf_right(geo))
        self.dL, self.dR = self.L.createData(), self.R.createData()
        self.nA = self.L.nq
        self.pen, self.board = self.L.getFrameId("pen_tip", pin.BODY), self.R.getFrameId("board", pin.BODY)
        self.cuffL, self.cuffR = self.L.getFrameId("cuff", pin.BODY), self.R.getFrameId("cuff", pin.BODY)

    def frames(self, q):
        pin = self.pin
        pin.framesForwardKinematics(self.L, self.dL, q[:self.nA])
        pin.framesForwardKinematics(self.R, self.dR, q[self.nA:])
        return self.dL.oMf[self.pen], self.dR.oMf[self.board]

    def residual(self, q, target):
        """Pen tip at `target` (board coordinates) and the pen perpendicular to the board."""
        pen, board = self.frames(q)
        x_co = board.rotation.T @ (pen.translation - board.translation)
        a = board.rotation.T @ pen.rotation[:, 2]
        return np.concatenate([x_co - target, a[:2]])

    def solve(self, target, q):
        """The five joints that put the pen on `target`, perpendicular (Newton, from q)."""
        q = np.array(q, dtype=float)
        for _ in range(60):
            r = self.residual(q, target)
            if np.max(np.abs(r)) < 1e-13:
                return q
            J = np.zeros((5, 5))
            for j in range(5):
                e = np.zeros(5)
                e[j] = 1e-7
                J[:, j] = (self.residual(q + e, target) - self.residual(q - e, target)) / 2e-7
            q = q - np.linalg.solve(J, r)
        raise RuntimeError("the pen cannot be put there")

    def path_point(self, phase):
        c = np.array([*PATH["centre"], 0.0])
        return c + PATH["radius"] * np.array([math.cos(phase), math.sin(phase), 0.0])


def reference_q0() -> np.ndarray:
    """exo_dual's default joint.q0: the reference man's pen on the path start."""
    ref = build(REFERENCE)
    task = Task(ref)
    guess = np.array([-0.5, 0.5, 1.1, RIGHT_ELBOW0, 0.0])
    return task.solve(task.path_point(PATH_START), guess)


def circle_joints(task: Task, q0, samples=72):
    """The joints along the whole drawn circle (pen on it, perpendicular), from q0."""
    out, q = [], q0
    for phase in PATH_START + np.linspace(0.0, 2 * math.pi, samples, endpoint=False):
        q = task.solve(task.path_point(phase), q)
        out.append(q)
    return np.array(out)


def subject_tables(subject: dict, ref: Geometry) -> dict:
    """The exo_dual parameters of one subject, and its two humans' limb impedance."""
    geo = build(subject, *mounts(ref))
    task = Task(geo)
    q0 = task.solve(task.path_point(PATH_START), reference_q0())
    joints = circle_joints(task, q0)
    pen, board = task.frames(q0)
    centre_w = board.act(np.array([*PATH["centre"], 0.0]))
    cuff_l, cuff_r = task.dL.oMf[task.cuffL].translation, task.dR.oMf[task.cuffR].translation
    start_w = pen.translation
    links = geo.left_links + geo.right_links
    joint_rows = geo.left_joints + geo.right_joints
    exo = {
        "joint.origin_xyz": [list(j[1]) for j in joint_rows],
        "link.mass": [b.mass for b in links],
        "link.com": [list(b.com) for b in links],
        "link.inertia": [[b.inertia[0, 0], b.inertia[0, 1], b.inertia[0, 2], b.inertia[1, 1], b.inertia[1, 2],
                          b.inertia[2, 2]] for b in links],
        "arm.cuff_offset": [list(geo.left_cuff), list(geo.right_cuff)],
        "pen_xyz": list(geo.pen_xyz),
        "board_xyz": list(geo.board_xyz),
        "hand_mass": geo.hand_mass,
        "joint.q0": list(q0),
    }
    human = human_tables(subject, cuff_l + (centre_w - start_w), start_w - centre_w, cuff_r)
    return {"exo_dual": exo, **human, "_joint_range": [joints.min(axis=0), joints.max(axis=0)],
            "_geometry": geo}
