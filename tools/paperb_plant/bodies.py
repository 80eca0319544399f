"""Rigid bodies (mass, centre of mass, inertia) and the rotations the geometry uses."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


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

