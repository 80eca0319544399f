"""The numbers the plant is built from: Winter's segment tables, the exoskeleton's assumed
parts, the board, the pen and the drawn circle, and paper B's five subjects."""
from __future__ import annotations

import math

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
