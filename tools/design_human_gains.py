#!/usr/bin/env python3
"""Design the human_hand tracking gains K = [K_p, K_v, K_a] of paper A eq. (1) by LQR
on the error dynamics of eqs. (2)-(5), and write them into the FMU's variable table.

The design is ``orchestrator.experiments.gains.design``, which a sweep also runs for every
subject it draws. Per axis the error state is E = [e, ed, edd] and the input is the jerk
of the error (eq. (5): Ed = A E + B (u'/m + f_e'/m - t''')), a triple integrator. The
weights put all state cost on the position error, Q = diag(omega^6, 0, 0), R = 1, so the
closed loop has Butterworth poles of radius omega: -omega and omega * (-1/2 +- j sqrt(3)/2).
omega = 12 rad/s gives K_a = 2 omega = 24 1/s, a muscle activation time constant of
42 ms, and a position bandwidth of the order of human pursuit tracking (about 2 Hz).
The table holds the reference subject's gains (design_mass 4 kg, strength 1, visual
delay 0.12 s: the FMU's defaults); ``orchestrator/experiments/gains.py`` says how mass,
weakness and delay change them.

Usage: design_human_gains.py [--check]   (--check: fail if the table is out of date)
"""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # also from a checkout that is not installed
from orchestrator.experiments.gains import OMEGA, error_dynamics  # noqa: E402,F401  (the tests read both here)
from orchestrator.experiments.gains import design as _design  # noqa: E402

TABLE = Path(__file__).resolve().parent.parent / "fmus" / "human_hand" / "variables.toml"


def design(omega: float = OMEGA) -> tuple[np.ndarray, np.ndarray]:
    """LQR gains [K_p, K_v, K_a] of the reference subject and the closed-loop poles."""
    return _design(omega)


def table_with(text: str, gains: dict[str, float]) -> str:
    for name, value in gains.items():
        pattern = re.compile(r'(\[\[var\]\]\nname = "' + name + r'"\n(?:[^\[]*?\n)?start = )([^\n]+)')
        text, count = pattern.subn(lambda m: m.group(1) + repr(float(value)), text)
        if count != 1:
            raise SystemExit(f"{TABLE}: could not find the start value of {name}")
    return text


def main(argv: list[str]) -> int:
    K, poles = design()
    gains = {"K_p": K[0], "K_v": K[1], "K_a": K[2]}
    print("K_p, K_v, K_a =", ", ".join(f"{k:.6g}" for k in K))
    print("closed-loop poles:", ", ".join(f"{p:.4g}" for p in sorted(poles, key=lambda z: z.imag)))
    old = TABLE.read_text()
    new = table_with(old, gains)
    if "--check" in argv:
        if new != old:
            print(f"{TABLE} is out of date: run tools/design_human_gains.py", file=sys.stderr)
            return 1
        return 0
    TABLE.write_text(new)
    print(f"wrote the gains into {TABLE}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
