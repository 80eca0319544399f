"""The files the tool writes, and `--check`."""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .data import PAPER_B_SUBJECTS, REFERENCE
from .geometry import build
from .numbers import rounded, same_numbers
from .task import reference_q0, subject_tables
from .urdf import urdf_left, urdf_right

ROOT = Path(__file__).resolve().parents[2]
URDF_DIR = ROOT / "fmus" / "exo_arm" / "urdf"
LEFT_URDF = URDF_DIR / "exo_dual_left3.urdf"
RIGHT_URDF = URDF_DIR / "exo_dual_right2.urdf"
VARIABLES = ROOT / "fmus" / "exo_arm" / "variables.toml"
SUBJECTS = ROOT / "scenarios" / "subjects_paperB.toml"


# ---------------------------------------------------------------- files
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(x.item() if isinstance(x, np.generic) else x) for x in v) + "]"
    return repr(rounded(v))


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
