"""Paper B's plant for one subject: the two exoskeleton arms of exo_dual, their wearer's
segments, the board and the pen, from the subject's height and weight.

    .venv/bin/python tools/paperB_plant.py            # write the URDFs and the subjects file
    .venv/bin/python tools/paperB_plant.py --check    # exit 1 if a written file is stale

Writes fmus/exo_arm/urdf/exo_dual_left3.urdf and exo_dual_right2.urdf (the FMU's
defaults: the reference man of exo_arm, 1.75 m and 75 kg), exo_dual's default joint.q0
in fmus/exo_arm/variables.toml, and the `exo_dual` and
`human_hand` tables of scenarios/subjects_paperB.toml (paper B's five subjects).
docs/paperB-plant.md gives the geometry and every choice; the numbers live here.

The anthropometric table is the one the 2-DOF arm's URDF quotes: Winter, "Biomechanics
and Motor Control of Human Movement", 4th ed. (Wiley, 2009), Table 4.1 (Dempster's
segment masses, centres of mass and radii of gyration, as fractions of body mass and
segment length) and Fig. 4.1 (Drillis and Contini's segment lengths as fractions of
height). Winter gives one radius of gyration per segment, about a transverse axis; the
longitudinal one is Dumas, Cheze and Verriest (J. Biomech. 40, 2007), Table 2, male.
The exoskeleton's own parts are assumed (EXO below), the same for every subject.
"""
from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
URDF_DIR = ROOT / "fmus" / "exo_arm" / "urdf"
LEFT_URDF = URDF_DIR / "exo_dual_left3.urdf"
RIGHT_URDF = URDF_DIR / "exo_dual_right2.urdf"
VARIABLES = ROOT / "fmus" / "exo_arm" / "variables.toml"
SUBJECTS = ROOT / "scenarios" / "subjects_paperB.toml"

# ---------------------------------------------------------------- Winter (2009)
# Table 4.1 (Dempster): mass / body mass, centre of mass / length from the proximal end,
# radius of gyration about the centre of mass / length (transverse axis).
SEGMENT = {
    "upper_arm": {"mass": 0.028, "com": 0.436, "gyration": 0.322},
    "forearm": {"mass": 0.016, "com": 0.430, "gyration": 0.303},
    "hand": {"mass": 0.006, "com": 0.506, "gyration": 0.297},
}
# Fig. 4.1 (Drillis and Contini): segment length / height.
LENGTH = {"upper_arm": 0.186, "forearm": 0.146, "hand": 0.108, "shoulder_width": 0.259}
# Dumas et al. (2007), Table 2 (male): longitudinal radius of gyration / length.
LONGITUDINAL_GYRATION = {"upper_arm": 0.14, "forearm": 0.11}

# ---------------------------------------------------------------- the exoskeleton and the task
# Assumed hardware, the same for every subject (kg, m). A tube is a uniform rod along its
# segment; a drive or bracket is a point-like mass with a small inertia of its own.
EXO = {
    "shoulder_bracket": 1.0,       # left arm, between abduction and flexion drives, at the shoulder
    "upper_tube": 0.8,             # upper-arm tube (per arm)
    "elbow_drive": 0.6,            # at the elbow, carried by the upper arm
    "forearm_tube": 0.5,           # forearm tube
    "pen_holder": 0.15,            # left wrist bracket holding the pen, at the hand point
    "pen": 0.02,                   # the pen, a rod from the hand point to its tip
    "pronation_drive": 0.4,        # right arm, at mid-forearm, carried by the proximal forearm
    "ring_bearing": 0.4,           # right arm, the pronation stage's ring (radius RING_RADIUS)
    "hand_bracket": 0.3,           # right arm, the bracket that carries the board, at the hand point
}
RING_RADIUS = 0.06
PEN_LENGTH = 0.10                  # from the hand point (the cuff) to the pen tip
BOARD = {"radius": 0.15, "thickness": 0.006, "mass": 0.35}   # a 3 mm-ish 30 cm disc of plywood
BOARD_GRIP = 0.03                  # the board's rim is this far from the right hand point
BOARD_RISE = 0.02                  # the board's top face above the right hand point
PATH = {"radius": 0.05, "centre": (-0.08, 0.04)}              # the drawn circle, board frame
PATH_START = 0.0                   # the pen starts at this angle on the circle (rad, from board x)
# The right upper arm is locked (only elbow flexion and pronation move): flexed forward
# and adducted by these angles. The right forearm's nominal elbow flexion.
RIGHT_UPPER_ARM = {"flexion": math.radians(35.0), "adduction": math.radians(12.0)}
RIGHT_ELBOW0 = math.radians(80.0)
REFERENCE = {"name": "reference", "sex": "male", "age": None, "height": 1.75, "weight": 75.0}

# Paper B, Sec. VI: the five subjects.
PAPER_B_SUBJECTS = [
    {"name": "subject1", "sex": "male", "age": 24, "height": 1.65, "weight": 59.0},
    {"name": "subject2", "sex": "male", "age": 25, "height": 1.81, "weight": 65.0},
    {"name": "subject3", "sex": "male", "age": 24, "height": 1.72, "weight": 72.0},
    {"name": "subject4", "sex": "female", "age": 23, "height": 1.60, "weight": 45.0},
    {"name": "subject5", "sex": "female", "age": 28, "height": 1.58, "weight": 51.0},
]


@dataclass
class Body:
    """A rigid body: mass, centre of mass and inertia about it, in its link frame."""
    mass: float
    com: np.ndarray
    inertia: np.ndarray  # 3x3

    @staticmethod
    def point(mass, at, radius=0.02):
        """A compact part: a solid sphere of the given radius."""
        return Body(mass, np.asarray(at, float), np.eye(3) * 0.4 * mass * radius**2)

    @staticmethod
    def rod(mass, start, end, radius=0.02):
        start, end = np.asarray(start, float), np.asarray(end, float)
        d = end - start
        length = float(np.linalg.norm(d))
        e = d / length
        i_t, i_l = mass * (length**2 / 12 + radius**2 / 4), 0.5 * mass * radius**2
        return Body(mass, 0.5 * (start + end), i_t * (np.eye(3) - np.outer(e, e)) + i_l * np.outer(e, e))

    @staticmethod
    def segment(mass, start, end, com_frac, r_transverse, r_longitudinal):
        """A body segment from Winter's table: COM and radii of gyration as fractions of its length."""
        start, end = np.asarray(start, float), np.asarray(end, float)
        d = end - start
        length = float(np.linalg.norm(d))
        e = d / length
        i_t, i_l = mass * (r_transverse * length) ** 2, mass * (r_longitudinal * length) ** 2
        return Body(mass, start + com_frac * d, i_t * (np.eye(3) - np.outer(e, e)) + i_l * np.outer(e, e))

    def __add__(self, other: "Body") -> "Body":
        m = self.mass + other.mass
        c = (self.mass * self.com + other.mass * other.com) / m
        inertia = np.zeros((3, 3))
        for b in (self, other):
            d = b.com - c
            inertia += b.inertia + b.mass * (d @ d * np.eye(3) - np.outer(d, d))
        return Body(m, c, inertia)


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rpy_of(R):
    """URDF roll-pitch-yaw of a rotation matrix (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])


def rpy_matrix(rpy):
    r, p, y = rpy
    cz, sz = math.cos(y), math.sin(y)
    return np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ rot_y(p) @ rot_x(r)


# ---------------------------------------------------------------- one subject
@dataclass
class Geometry:
    """Everything of one subject's plant, as the URDFs and the FMU parameters hold it."""
    subject: dict
    lengths: dict
    left_joints: list      # (name, xyz, rpy, axis, lower, upper, effort)
    right_joints: list
    left_links: list       # Body per moving link
    right_links: list
    left_cuff: np.ndarray
    right_cuff: np.ndarray
    pen_xyz: np.ndarray
    pen_rpy: np.ndarray
    board_xyz: np.ndarray
    board_rpy: np.ndarray
    board: Body            # in the board frame
    hand_mass: float
    q0: np.ndarray | None = None


def segments(height: float, weight: float) -> dict:
    L = {k: f * height for k, f in LENGTH.items()}
    L["hand_point"] = SEGMENT["hand"]["com"] * L["hand"]  # the cuff: the hand's centre of mass
    return L


def build(subject: dict, pen_frame=None, board_frame=None) -> Geometry:
    """The geometry of one subject. The pen and board mounts (exoskeleton hardware, the
    same for every subject) are designed on the reference man; pass them in for others."""
    H, W = subject["height"], subject["weight"]
    L = segments(H, W)
    Lu, Lf, hp = L["upper_arm"], L["forearm"], L["hand_point"]
    seg = SEGMENT
    lon = LONGITUDINAL_GYRATION

    # Left arm (paper B's manipulator I): shoulder abduction (about x), shoulder flexion
    # (about -y), elbow flexion (about -y). At q = 0 the arm hangs along -z.
    sL = np.array([0.0, L["shoulder_width"] / 2, 0.0])
    left_joints = [
        ("l_shoulder_abduction", sL, np.zeros(3), (1.0, 0.0, 0.0), -1.0, 1.2, 40.0),
        ("l_shoulder_flexion", np.zeros(3), np.zeros(3), (0.0, -1.0, 0.0), -0.5, 1.8, 40.0),
        ("l_elbow_flexion", np.array([0.0, 0.0, -Lu]), np.zeros(3), (0.0, -1.0, 0.0), 0.1, 2.4, 25.0),
    ]
    down = np.array([0.0, 0.0, -1.0])
    bracket = Body.point(EXO["shoulder_bracket"], (0.0, 0.0, -0.03), radius=0.05)
    upper = (Body.segment(seg["upper_arm"]["mass"] * W, np.zeros(3), Lu * down, seg["upper_arm"]["com"],
                          seg["upper_arm"]["gyration"], lon["upper_arm"])
             + Body.rod(EXO["upper_tube"], np.zeros(3), Lu * down, radius=0.05)
             + Body.point(EXO["elbow_drive"], Lu * down, radius=0.04))
    cuff_l = (Lf + hp) * down
    forearm = (Body.segment(seg["forearm"]["mass"] * W, np.zeros(3), Lf * down, seg["forearm"]["com"],
                            seg["forearm"]["gyration"], lon["forearm"])
               + Body.rod(EXO["forearm_tube"], np.zeros(3), Lf * down, radius=0.04)
               + Body.point(EXO["pen_holder"], cuff_l, radius=0.03))

    # Right arm (manipulator II): elbow flexion (about -y) and forearm pronation (about
    # the forearm's axis, z of its link); the upper arm is locked. At q = 0 the forearm
    # hangs along -z from the elbow.
    sR = np.array([0.0, -L["shoulder_width"] / 2, 0.0])
    u = rot_x(RIGHT_UPPER_ARM["adduction"]) @ rot_y(-RIGHT_UPPER_ARM["flexion"]) @ down
    elbow_r = sR + Lu * u
    half = 0.5 * Lf
    right_joints = [
        ("r_elbow_flexion", elbow_r, np.zeros(3), (0.0, -1.0, 0.0), 0.1, 2.4, 25.0),
        ("r_forearm_pronation", np.array([0.0, 0.0, -half]), np.zeros(3), (0.0, 0.0, 1.0), -1.2, 1.2, 8.0),
    ]
    forearm_r = (Body.segment(seg["forearm"]["mass"] * W, np.zeros(3), Lf * down, seg["forearm"]["com"],
                              seg["forearm"]["gyration"], lon["forearm"])
                 + Body.rod(EXO["forearm_tube"], np.zeros(3), Lf * down, radius=0.04)
                 + Body.point(EXO["pronation_drive"], half * down, radius=0.04))
    cuff_r = (half + hp) * down
    ring = Body(EXO["ring_bearing"], np.array([0.0, 0.0, -0.02]),
                np.diag([0.5, 0.5, 1.0]) * EXO["ring_bearing"] * RING_RADIUS**2)
    distal = ring + Body.point(EXO["hand_bracket"], cuff_r, radius=0.03)

    geo = Geometry(subject, L, left_joints, right_joints, [bracket, upper, forearm], [forearm_r, distal],
                   cuff_l, cuff_r, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3),
                   _board_body(), seg["hand"]["mass"] * W)
    if pen_frame is None:
        pen_frame, board_frame = _design_mounts(geo)
        pen_frame = (pen_frame[0] - cuff_l, pen_frame[1])
        board_frame = (board_frame[0] - cuff_r, board_frame[1])
    # the pen holder and the board bracket sit at the hand: offsets from the cuff point
    geo.pen_xyz, geo.pen_rpy = cuff_l + pen_frame[0], pen_frame[1]
    geo.board_xyz, geo.board_rpy = cuff_r + board_frame[0], board_frame[1]
    # the pen is part of the left forearm link
    tip = geo.pen_xyz
    geo.left_links[2] = geo.left_links[2] + Body.rod(EXO["pen"], cuff_l, tip, radius=0.005)
    return geo


def _board_body() -> Body:
    """A uniform disc under the board frame's origin (the centre of its top face)."""
    m, r, t = BOARD["mass"], BOARD["radius"], BOARD["thickness"]
    i_xy = m * (3 * r**2 + t**2) / 12
    return Body(m, np.array([0.0, 0.0, -t / 2]), np.diag([i_xy, i_xy, 0.5 * m * r**2]))


def _design_mounts(geo: Geometry):
    """On the reference man: the board is horizontal, its rim BOARD_GRIP medial of the
    right hand point at the nominal right pose; the pen tip sits on the path start with
    the pen vertical (perpendicular to the board), the left arm at the inverse kinematics
    of that point. Returns ((pen xyz, rpy), (board xyz, rpy)) in the last links' frames."""
    import pinocchio as pin
    right = pin.buildModelFromXML(urdf_right(geo, with_board=False))
    rd = right.createData()
    qr = np.array([RIGHT_ELBOW0, 0.0])
    pin.forwardKinematics(right, rd, qr)
    M_hand = rd.oMi[right.njoints - 1]
    hand_w = M_hand.act(geo.right_cuff)
    centre_w = hand_w + np.array([0.0, BOARD["radius"] + BOARD_GRIP, BOARD_RISE])
    R_board_link = M_hand.rotation.T  # board axes = world axes at the nominal pose
    board_xyz = M_hand.actInv(centre_w)
    c = np.array([*PATH["centre"], 0.0])
    start_w = centre_w + c + PATH["radius"] * np.array([math.cos(PATH_START), math.sin(PATH_START), 0.0])
    hand_target = start_w + np.array([0.0, 0.0, PEN_LENGTH])
    left = pin.buildModelFromXML(urdf_left(geo, with_pen=False))
    ld = left.createData()
    fid = left.getFrameId("cuff", pin.BODY)
    q = np.array([0.2, 0.6, 1.4])
    for _ in range(100):
        pin.framesForwardKinematics(left, ld, q)
        err = hand_target - ld.oMf[fid].translation
        if np.linalg.norm(err) < 1e-14:
            break
        J = pin.computeFrameJacobian(left, ld, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        q = q + np.linalg.solve(J, err)
    else:
        raise RuntimeError("left-arm inverse kinematics did not converge")
    pin.forwardKinematics(left, ld, q)
    M_fore = ld.oMi[left.njoints - 1]
    pen_xyz = M_fore.actInv(start_w)
    # the pen frame's z: up the pen (world z at the nominal pose); its x: the link's y
    # projected off z (the pen is round, so the spin about z is free; this one keeps the
    # roll-pitch-yaw far from pitch = 90 degrees, where it is ill-conditioned)
    z = M_fore.rotation.T @ np.array([0.0, 0.0, 1.0])
    x = np.array([0.0, 1.0, 0.0]) - z[1] * z
    x /= np.linalg.norm(x)
    R_pen_link = np.column_stack([x, np.cross(z, x), z])
    return (pen_xyz, rpy_of(R_pen_link)), (board_xyz, rpy_of(R_board_link))


# ---------------------------------------------------------------- written numbers
# Every number written is rounded to 1e-12 in its SI unit (m, rad, kg, kg m^2, s, N/m), and
# the tool's own pinocchio models are built from the same rounded URDF text. The values come
# through pinocchio and LAPACK (the inverse kinematics, the mounts' frames),
# whose last bits move from one version to the next (measured: up to 2.4e-15 between the
# OpenBLAS kernels in docs/setup.md), and nothing the design means is below a picometre or a picoradian.
# Rounded, the files are the same on every machine but for a value within 1e-15 of a
# rounding boundary; `--check` compares within CHECK_ATOL (one step of that grid and a half)
# so that such a value is no failure.
DECIMALS = 12
CHECK_ATOL = 1.5e-12
_NUMBER = re.compile(r"-?\d+\.\d*(?:e[-+]?\d+)?|-?\d+e[-+]?\d+|-?\d+")


def _rounded(x) -> float:
    return round(float(x), DECIMALS) + 0.0  # + 0.0: no "-0.0"


def same_numbers(old: str, new: str, atol: float = CHECK_ATOL) -> bool:
    """The two texts differ only in numbers, each within `atol`."""
    old_numbers, new_numbers = _NUMBER.findall(old), _NUMBER.findall(new)
    return (_NUMBER.split(old) == _NUMBER.split(new) and len(old_numbers) == len(new_numbers)
            and all(abs(float(a) - float(b)) <= atol for a, b in zip(old_numbers, new_numbers)))


# ---------------------------------------------------------------- URDF text
def _f(x) -> str:
    return repr(_rounded(x)) if x != 0 else "0"


def _v(v) -> str:
    return " ".join(_f(x) for x in v)


def _inertial(body: Body) -> str:
    I = body.inertia
    return (f'    <inertial>\n      <origin xyz="{_v(body.com)}" rpy="0 0 0"/>\n      <mass value="{_f(body.mass)}"/>\n'
            f'      <inertia ixx="{_f(I[0, 0])}" ixy="{_f(I[0, 1])}" ixz="{_f(I[0, 2])}" iyy="{_f(I[1, 1])}" '
            f'iyz="{_f(I[1, 2])}" izz="{_f(I[2, 2])}"/>\n    </inertial>\n')


def _chain(name, header, joints, links, link_names, fixed) -> str:
    out = ['<?xml version="1.0"?>\n', header, f'<robot name="{name}">\n  <link name="base"/>\n']
    parent = "base"
    for (jname, xyz, rpy, axis, lo, hi, effort), body, lname in zip(joints, links, link_names):
        out.append(f'  <joint name="{jname}" type="revolute">\n    <parent link="{parent}"/>\n'
                   f'    <child link="{lname}"/>\n    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n'
                   f'    <axis xyz="{_v(axis)}"/>\n'
                   f'    <limit lower="{_f(lo)}" upper="{_f(hi)}" effort="{_f(effort)}" velocity="4"/>\n  </joint>\n')
        out.append(f'  <link name="{lname}">\n{_inertial(body)}  </link>\n')
        parent = lname
    for fname, xyz, rpy, body in fixed:
        out.append(f'  <joint name="{fname}" type="fixed">\n    <parent link="{parent}"/>\n'
                   f'    <child link="{fname}"/>\n    <origin xyz="{_v(xyz)}" rpy="{_v(rpy)}"/>\n  </joint>\n')
        if body is None:
            out.append(f'  <link name="{fname}"/>\n')
            continue
        visual = ""
        if fname == "board":  # the contact disc: its radius and thickness, read by urdf_dual.py
            visual = (f'    <visual>\n      <origin xyz="0 0 {_f(-BOARD["thickness"] / 2)}" rpy="0 0 0"/>\n'
                      f'      <geometry><cylinder radius="{_f(BOARD["radius"])}" length="{_f(BOARD["thickness"])}"/>'
                      f'</geometry>\n    </visual>\n')
        out.append(f'  <link name="{fname}">\n{_inertial(body)}{visual}  </link>\n')
    out.append("</robot>\n")
    return "".join(out)


def _header(geo: Geometry, what: str) -> str:
    s = geo.subject
    return (f"<!-- {what}\n     Generated by tools/paperB_plant.py for a {s['height']:.2f} m, {s['weight']:.0f} kg "
            f"subject (do not edit; run the tool).\n     Base frame: the subject's torso, origin midway between "
            f"the shoulder joints, x forward, y left, z up.\n     Segments: Winter (2009) Table 4.1 and Fig. 4.1; "
            f"exoskeleton parts assumed (tools/paperB_plant.py, EXO).\n     Values rounded to 1e-12 (the tool says why): "
            f"this file is the reference of the pinocchio tests. -->\n")


def urdf_left(geo: Geometry, with_pen=True) -> str:
    fixed = [("cuff", geo.left_cuff, np.zeros(3), None)]
    if with_pen:
        fixed.append(("pen_tip", geo.pen_xyz, geo.pen_rpy, None))
    return _chain("exo_dual_left3", _header(geo, "Paper B's manipulator I: the left arm (3 joints) holding the pen. "
                                           "pen_tip: origin at the tip, z along the pen towards the hand."),
                  geo.left_joints, geo.left_links, ["l_shoulder_bracket", "l_upper_arm", "l_forearm"], fixed)


def urdf_right(geo: Geometry, with_board=True) -> str:
    fixed = [("cuff", geo.right_cuff, np.zeros(3), None)]
    if with_board:
        fixed.append(("board", geo.board_xyz, geo.board_rpy, geo.board))
    return _chain("exo_dual_right2", _header(geo, "Paper B's manipulator II: the right arm (2 joints; the upper arm "
                                            "locked) holding the board. board: origin at the centre of its top face, "
                                            "z its outward normal; its inertial is the board's."),
                  geo.right_joints, geo.right_links, ["r_forearm", "r_hand"], fixed)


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


# ---------------------------------------------------------------- the humans (human_hand, mode 1)
# Synthetic, scaled on body mass (muscle cross-section grows with it): the hand's static
# stiffness in the horizontal plane is 300-700 N/m along its major axis and about half
# across (Mussa-Ivaldi, Hogan and Bizzi, J. Neurosci. 5, 1985); its damping is about
# 0.04 s times the stiffness (Tsuji et al., Biol. Cybern. 72, 1995: B = 5-20 N.s/m). The
# variable stiffness of co-contraction: +-20 % around K, at 0.2-0.6 Hz.
K_PER_KG = (6.0, 4.5)          # N/m per kg of body mass: forward (x), lateral (y)
B_OVER_K = 0.04                # s
STIFFNESS_VARIATION = 0.2
STIFFNESS_VARIATION_FREQUENCY = 0.4
# Paper B Fig. 10 gives F_d and the completion time t_c of subjects 1, 3 and 5; subjects 2
# and 4 (not shown in the paper) get the mean of their neighbours' (synthetic).
FIG10 = {"subject1": ((0.15, 0.5), 22.4), "subject3": ((0.2, 0.6), 19.2), "subject5": ((0.25, 0.7), 14.1)}
FD_RATE = 0.02                 # N/s, every subject in Fig. 10


def intention(name: str):
    if name in FIG10:
        return FIG10[name]
    a, b = {"subject2": ("subject1", "subject3"), "subject4": ("subject3", "subject5")}[name]
    (fa, ta), (fb, tb) = FIG10[a], FIG10[b]
    return tuple(0.5 * (x + y) for x, y in zip(fa, fb)), 0.5 * (ta + tb)


def lap_time(fd_a, t_c) -> float:
    """path_lap_time: the lap at |F_d| = 1 N that makes one lap take t_c,
    integral_0^t_c |F_d(t)| / (1 N) dt (Simpson's rule on 2000 intervals)."""
    t = np.linspace(0.0, t_c, 2001)
    f = np.hypot(fd_a[0] + FD_RATE * t, fd_a[1] + FD_RATE * t)
    return float((t_c / 6000.0) * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum()))


def human_tables(subject, centre_hand, start_offset, cuff_r) -> dict:
    W = subject["weight"]
    K = [K_PER_KG[0] * W, K_PER_KG[1] * W]
    B = [B_OVER_K * k for k in K]
    seed = 40 + int(subject["name"][-1])
    common = {"mode": 1, "limb_stiffness": K, "limb_damping": B, "stiffness_variation": STIFFNESS_VARIATION,
              "stiffness_variation_frequency": STIFFNESS_VARIATION_FREQUENCY, "prediction": False}
    if subject["name"] == "reference":
        fd_a, t_c = (0.15, 0.5), 22.4
    else:
        fd_a, t_c = intention(subject["name"])
    left = {**common, "seed": seed, "fd_a": list(fd_a), "fd_b": [FD_RATE, FD_RATE],
            "path_centre": list(centre_hand[:2]), "path_radius": PATH["radius"],
            "path_phase0": math.atan2(start_offset[1], start_offset[0]), "path_lap_time": lap_time(fd_a, t_c),
            "path_laps": 1}
    right = {**common, "seed": seed + 10, "fd_a": [0.0, 0.0], "fd_b": [0.0, 0.0], "path_centre": list(cuff_r[:2]),
             "path_radius": 0.0, "path_laps": 0}
    return {"human_left": left, "human_right": right, "_t_c": t_c}


# ---------------------------------------------------------------- files
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x.item() if isinstance(x, np.generic) else x) for x in v) + "]"
    return repr(_rounded(v))


def subjects_text() -> str:
    ref = build(REFERENCE)
    out = [SUBJECTS_HEADER]
    for s in PAPER_B_SUBJECTS:
        t = subject_tables(s, ref)
        out.append(f"\n[subjects.{s['name']}]\nsex = \"{s['sex']}\"\nage = {s['age']}\n"
                   f"height_m = {s['height']}\nweight_kg = {s['weight']}\ncompletion_time = {t['_t_c']}\n")
        for table in ("exo_dual", "human_left", "human_right"):
            out.append(f"\n[subjects.{s['name']}.{table}]\n")
            for k, v in t[table].items():
                key = f'"{k}"' if "." in k else k
                out.append(f"{key} = {_toml_value(v)}\n")
    return "".join(out)


SUBJECTS_HEADER = """\
# Paper B's five subjects (Sec. VI: sex, age, height, weight as printed there), for the
# dual-arm plant exo_dual and two human_hand instances in limb-impedance mode.
# WRITTEN by tools/paperB_plant.py (do not edit; run it again). Not scenarios/subjects.toml:
# paper A's code expects a group 1-3 for every subject there.
#
# exo_dual: the segment lengths, masses and inertias from the subject's height and weight by
# Winter (2009) Table 4.1 and Fig. 4.1 (the table exo_arm's URDFs quote), with the same
# exoskeleton parts and the same pen and board mounts at the hands for everyone; joint.q0
# puts the pen on the drawn circle's start, perpendicular to the board (the tool's inverse
# kinematics). Values the table keeps from the URDF defaults are not repeated.
# human_left (the drawing hand, wired to exo_dual's x_hand[1..2] and u[1..2]) and
# human_right (the hand that holds the board, x_hand[4..5], u[4..5]): paper B eq. (6),
# SYNTHETIC: K = (6.0, 4.5) N/m per kg of body mass (forward, lateral), within the hand
# stiffness of Mussa-Ivaldi, Hogan and Bizzi (1985); B_e = 0.04 s x K (Tsuji et al. 1995);
# Delta K(t) = +-20 % of K at about 0.4 Hz, seeded per subject. The intention F_d and the
# completion time are paper B Fig. 10's for subjects 1, 3 and 5; subjects 2 and 4, whom the
# paper does not show, get the mean of their neighbours'. path_lap_time makes one lap of
# the circle take completion_time: the integral of |F_d(t)| / (1 N) over it.
# The keys of each table are the FMU's parameter names.
"""


_DEFAULT_Q0 = re.compile(r'(\[variants\.exo_dual\].*?\nstart = \{ "joint\.q0" = )\[[^\]]*\]', re.S)


def variables_text(text: str, q0) -> str:
    """exo_arm's variable table with exo_dual's default joint.q0 (the reference man's)."""
    new, count = _DEFAULT_Q0.subn(lambda m: m.group(1) + _toml_value(list(q0)), text)
    if count != 1:
        raise SystemExit(f"{VARIABLES}: no start joint.q0 in [variants.exo_dual]")
    return new


def write(check: bool) -> int:
    ref = build(REFERENCE)
    files = {LEFT_URDF: urdf_left(ref), RIGHT_URDF: urdf_right(ref), SUBJECTS: subjects_text(),
             VARIABLES: variables_text(VARIABLES.read_text(), reference_q0())}
    stale = [p for p, text in files.items() if not p.exists() or not same_numbers(p.read_text(), text)]
    if check:
        for p in stale:
            print(f"{p.relative_to(ROOT)} is not what tools/paperB_plant.py writes; run it")
        return 1 if stale else 0
    for p, text in files.items():
        p.write_text(text)
    print("wrote", ", ".join(str(p.relative_to(ROOT)) for p in files))
    return 0


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a written file is stale")
    sys.exit(write(parser.parse_args().check))
