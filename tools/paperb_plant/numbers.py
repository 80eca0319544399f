"""How the tool writes numbers, and how `--check` compares them."""
from __future__ import annotations

import re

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


def rounded(x) -> float:
    return round(float(x), DECIMALS) + 0.0  # + 0.0: no "-0.0"


def same_numbers(old: str, new: str, atol: float = CHECK_ATOL) -> bool:
    """The two texts differ only in numbers, each within `atol`."""
    old_numbers, new_numbers = _NUMBER.findall(old), _NUMBER.findall(new)
    return (_NUMBER.split(old) == _NUMBER.split(new) and len(old_numbers) == len(new_numbers)
            and all(abs(float(a) - float(b)) <= atol for a, b in zip(old_numbers, new_numbers)))
