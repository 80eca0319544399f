"""One subject's plant: the joints, links, cuffs and the pen and board mounts."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .bodies import Body, rot_x, rot_y, rpy_of
from .data import (BOARD, BOARD_GRIP, BOARD_RISE, EXO, LENGTH, LONGITUDINAL_GYRATION, PATH, PATH_START, PEN_LENGTH,
                   RIGHT_ELBOW0, RIGHT_UPPER_ARM, RING_RADIUS, SEGMENT)
from .urdf import urdf_left, urdf_right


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


def segments(height: float) -> dict:
    L = {k: f * height for k, f in LENGTH.items()}
    L["hand_point"] = SEGMENT["hand"]["com"] * L["hand"]  # the cuff: the hand's centre of mass
    return L


def build(subject: dict, pen_frame=None, board_frame=None) -> Geometry:
    """The geometry of one subject. The pen and board mounts (exoskeleton hardware, the
    same for every subject) are designed on the reference man; pass them in for others."""
    H, W = subject["height"], subject["weight"]
    L = segments(H)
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
