"""Paper B's plant for one subject: the two exoskeleton arms of exo_dual, their wearer's
segments, the board and the pen, from the subject's height and weight.

    .venv/bin/python tools/paperB_plant.py            # write the URDFs and the subjects file
    .venv/bin/python tools/paperB_plant.py --check    # exit 1 if a written file is stale

This package is the tool; tools/paperB_plant.py is its command. The modules: data (the
tables and the assumed parts), bodies, geometry (one subject's plant), urdf (its text),
task (pinocchio: the pen on the circle), humans (the limb impedance), numbers (how values
are written and compared), files (what is written, and --check).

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

from .bodies import Body
from .data import BOARD, PAPER_B_SUBJECTS, PATH, PATH_START, REFERENCE
from .files import write
from .geometry import Geometry, build
from .numbers import CHECK_ATOL, DECIMALS
from .task import Task, circle_joints, reference_q0, subject_tables
from .urdf import urdf_left, urdf_right

__all__ = ["BOARD", "Body", "CHECK_ATOL", "DECIMALS", "Geometry", "PAPER_B_SUBJECTS", "PATH", "PATH_START", "REFERENCE",
           "Task", "build", "circle_joints", "reference_q0", "subject_tables", "urdf_left", "urdf_right", "write"]
