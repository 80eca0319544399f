"""Kinematics helper: the task-space x and xd that the arm FMU computes from its own
state, computed here from the measured q and qd (the drives measure joints only).

Planar two-link arm of paper A, A(10): x = [l1 c1 + l2 c12, l1 s1 + l2 s12], xd = J(q) qd.
The link lengths come from the arm's parameters, the ones its FMU would use: l1 is the
elbow's origin along the upper arm (``joint[2].origin_xyz[1]``) and l2 the end effector's
along the forearm (``ee_offset[1]``). Any other geometry (joint axes not along z, frame
rotations, offsets off the links' x axes) is refused rather than approximated.

The one source of the arm's kinematics is the FMU's C, ``fmus/exo_arm/chain.c``
(``planar_kinematics``, with xd = J qd in ``model.c``). This is its planar two-joint
case written out, operation for operation, and tests/test_hw_bridge_kinematics.py
checks that it gives the FMU's x and xd bit for bit. A copy rather than a call: no
shared library of the project's run time exports chain.c (the FMU's binary hides its
symbols, and ``build/testlib`` is a test build, one per variant), and the bridge must
not need a test build to run.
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
    """End-effector position and velocity of a planar 2-link arm: (x1, x2, xd1, xd2),
    in chain.c's order of operations (module doc): the forearm's orientation by angle
    addition (c12 = c1 c2 - s1 s2), the Jacobian's columns z x (x - o_i) with o_i joint
    i's origin, xd summed joint by joint. Scalar math: this runs in the 1 kHz loop,
    where numpy's per-call cost dominates."""
    l1, l2 = lengths
    q1, q2, qd1, qd2 = float(q[0]), float(q[1]), float(qd[0]), float(qd[1])
    c1, s1, c2, s2 = math.cos(q1), math.sin(q1), math.cos(q2), math.sin(q2)
    c12, s12 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2
    elbow1, elbow2 = c1 * l1, s1 * l1
    x1, x2 = elbow1 + c12 * l2, elbow2 + s12 * l2
    return x1, x2, -x2 * qd1 + -(x2 - elbow2) * qd2, x1 * qd1 + (x1 - elbow1) * qd2
