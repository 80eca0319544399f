"""Kinematics helper: the task-space x and xd that the arm FMU computes from its own
state, computed here from the measured q and qd (the drives measure joints only).

Planar two-link arm of paper A, A(10): x = [l1 c1 + l2 c12, l1 s1 + l2 s12], xd = J(q) qd.
The link lengths come from the arm's parameters, the ones its FMU would use: l1 is the
elbow's origin along the upper arm (``joint[2].origin_xyz[1]``) and l2 the end effector's
along the forearm (``ee_offset[1]``). Any other geometry (joint axes not along z, frame
rotations, offsets off the links' x axes) is refused rather than approximated.
"""
from __future__ import annotations

import math

L1, L2 = "joint[2].origin_xyz[1]", "ee_offset[1]"
# what the two-link formula assumes: every other component of the chain's geometry
PLANAR = {**{f"joint[{j}].axis[{c}]": 0.0 for j in (1, 2) for c in (1, 2)},
          **{f"joint[{j}].origin_rpy[{c}]": 0.0 for j in (1, 2) for c in (1, 2, 3)},
          "joint[1].origin_xyz[1]": 0.0, "joint[1].origin_xyz[2]": 0.0, "joint[2].origin_xyz[2]": 0.0,
          "ee_offset[2]": 0.0}


def link_lengths(parameters: dict[str, float]) -> tuple[float, float]:
    """(l1, l2) of a planar two-link arm from its scalar FMU parameters.

    Parameters
    ----------
    parameters : scalar parameter name -> value (the FMU's start values with the
        scenario's overrides applied)

    Raises
    ------
    ValueError
        The parameters describe an arm the two-link formula does not (the message names
        the parameter).
    """
    for name, expected in PLANAR.items():
        if parameters.get(name, expected) != expected:
            raise ValueError(f"the kinematics helper models a planar two-link arm (joint axes along z, no frame "
                             f"rotations, links along x): {name} = {parameters[name]} is not {expected:g}")
    for j in (1, 2):
        if not parameters.get(f"joint[{j}].axis[3]", 1.0) > 0:
            raise ValueError(f"the kinematics helper needs joint {j}'s axis along +z")
    l1, l2 = float(parameters[L1]), float(parameters[L2])
    if not (l1 > 0 and l2 > 0):
        raise ValueError(f"link lengths must be > 0, got {L1} = {l1}, {L2} = {l2}")
    return l1, l2


def planar_fk(q, qd, lengths) -> tuple[float, float, float, float]:
    """End-effector position and velocity of a planar 2-link arm: (x1, x2, xd1, xd2).
    Scalar math: this runs in the 1 kHz loop, where numpy's per-call cost dominates."""
    l1, l2 = lengths
    q1, q12 = float(q[0]), float(q[0] + q[1])
    qd1, qd12 = float(qd[0]), float(qd[0] + qd[1])
    c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q12), math.sin(q12)
    return (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12,
            -l1 * s1 * qd1 - l2 * s12 * qd12, l1 * c1 * qd1 + l2 * c12 * qd12)
