"""Kinematics helper: the task-space x and xd that the arm FMU computes from its own
state, computed here from the measured q and qd (the drives measure joints only).

Planar two-link arm of paper A, A(10): x = [l1 c1 + l2 c12, l1 s1 + l2 s12], xd = J(q) qd.
"""
from __future__ import annotations

import math


def planar_fk(q, qd, lengths) -> tuple[float, float, float, float]:
    """End-effector position and velocity of a planar 2-link arm: (x1, x2, xd1, xd2).
    Scalar math: this runs in the 1 kHz loop, where numpy's per-call cost dominates."""
    l1, l2 = lengths
    q1, q12 = float(q[0]), float(q[0] + q[1])
    qd1, qd12 = float(qd[0]), float(qd[0] + qd[1])
    c1, s1, c12, s12 = math.cos(q1), math.sin(q1), math.cos(q12), math.sin(q12)
    return (l1 * c1 + l2 * c12, l1 * s1 + l2 * s12,
            -l1 * s1 * qd1 - l2 * s12 * qd12, l1 * c1 * qd1 + l2 * c12 * qd12)
