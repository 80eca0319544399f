"""The human's tracking gains K = [K_p, K_v, K_a] of paper A eq. (1), designed by LQR
for one subject: its mass, its weakness and its visual delay.

Per axis the error state is E = [e, ed, edd] (eqs. (2)-(5)). The human commands the rate
of its muscle force u' (N/s); with strength s (the ``human_hand`` FMU scales its force
by s) and the mass m its internal model moves (``design_mass``), the error jerk is
s u'/m, so the design plant is E' = A E + [0, 0, s/m]^T u'. The cost puts all state
weight on the position error and an effort weight on u', J = int(w^6 e^2 + (u'/m0)^2) dt,
with m0 = 4 kg the reference mass. Substituting v = s u'/m gives the unit-input problem
of the triple integrator with the position weight w^6 (m0 s / m)^2, whose closed loop
has Butterworth poles of radius

    omega = OMEGA (m0 s / m)^(1/3) min(1, D0 / D):

a heavier or weaker subject is slower. The last factor is the visual delay D: the loop
bandwidth that a subject can use falls with its delay (McRuer's crossover model: the
crossover frequency times the effective delay is about constant across subjects), and
never exceeds the reference's, whose bandwidth its muscle activation sets (K_a = 2 OMEGA
= 24 1/s, 42 ms). The reference subject (m0 = 4 kg, s = 1, D0 = 0.12 s, the FMU's
defaults) gets OMEGA = 12 rad/s exactly, the gains of the FMU's variable table.

The FMU's law uses its efference copy (edd = u/m - a, its own command, not s u/m), so
its closed loop on a mass m is  lambda^3 + K_a lambda^2 + s K_v lambda + s K_p:  the
design's unit-input gains k are realized by K_p = k_0 / s, K_v = k_1 / s, K_a = k_2.

``tools/design_human_gains.py`` writes the reference gains into the FMU's table; a sweep
designs the gains of every subject it draws, through the extension's ``designs`` hook
(``orchestrator.sweep.design``).
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np

OMEGA = 12.0                                                          # rad/s, the reference's pole radius
DEPENDS_ON = ("design_mass", "strength", "visual_delay")             # the human_hand parameters the design reads
GAINS = ("K_p", "K_v", "K_a")
# The design's gains are kept to 12 significant digits. LAPACK's rounding (through
# python-control's Riccati solve) moves them in the last bits from one version of scipy,
# numpy or OpenBLAS kernel to another (up to 2.2e-15 relative between the sets measured in
# docs/setup.md; the reference's K_p is 1727.9999999999984 or ...945 or ...968 against the
# analytic OMEGA^3 = 1728), while nothing the design means is past the 12th digit. Rounded, the table and every drawn subject get the same
# gains on every machine, and the reference's are exactly [1728, 288, 24].
DESIGN_DIGITS = 12


def error_dynamics() -> tuple[np.ndarray, np.ndarray]:
    """The triple integrator of eq. (5), unit input (the error jerk)."""
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]])
    B = np.array([[0.0], [0.0], [1.0]])
    return A, B


@lru_cache(maxsize=1)
def reference() -> dict[str, float]:
    """The reference subject: the human_hand FMU's own defaults of DEPENDS_ON, read from the
    built FMU's model description (4 kg, strength 1, 0.12 s), never copied here."""
    from ..cosim import fmu_dir, start_values

    fmu = fmu_dir() / "human_hand.fmu"
    return {name: float(start_values(fmu, name)) for name in DEPENDS_ON}


def _subject(mass, strength, delay) -> tuple[float, float, float]:
    """A subject's (mass, strength, delay), the reference's where not given."""
    ref = reference()
    return (ref["design_mass"] if mass is None else mass, ref["strength"] if strength is None else strength,
            ref["visual_delay"] if delay is None else delay)


def pole_radius(omega: float = OMEGA, *, mass: float | None = None, strength: float | None = None,
                delay: float | None = None) -> float:
    """The closed-loop pole radius of a subject, rad/s (module docstring)."""
    mass, strength, delay = _subject(mass, strength, delay)
    if not (mass > 0 and strength > 0 and delay >= 0):
        raise ValueError(f"a designed subject needs mass > 0, strength > 0 and delay >= 0; got mass = {mass}, "
                         f"strength = {strength}, delay = {delay}")
    m0, d0 = reference()["design_mass"], reference()["visual_delay"]
    delay_factor = 1.0 if delay <= d0 else d0 / delay
    return omega * (m0 * strength / mass) ** (1.0 / 3.0) * delay_factor


def design(omega: float = OMEGA, *, mass: float | None = None, strength: float | None = None,
           delay: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """LQR gains of the ``human_hand`` FMU for one subject.

    Parameters
    ----------
    omega : the reference subject's pole radius, rad/s
    mass : the mass the subject's internal model moves (``design_mass``), kg
    strength : the subject's strength, 0 < s <= 1 (``strength``)
    delay : the subject's visual delay, s (``visual_delay``)

    Returns
    -------
    K : [K_p, K_v, K_a], the FMU's parameters
    poles : the closed-loop poles of the subject's loop, 1/s
    """
    K, poles = unrounded_design(omega, mass=mass, strength=strength, delay=delay)
    return np.array([significant(x, DESIGN_DIGITS) for x in K]), poles


def unrounded_design(omega: float = OMEGA, *, mass: float | None = None, strength: float | None = None,
                     delay: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``design``'s gains as the Riccati solve gives them, before rounding, and the poles."""
    import control

    mass, strength, delay = _subject(mass, strength, delay)
    radius = pole_radius(omega, mass=mass, strength=strength, delay=delay)
    A, B = error_dynamics()
    k, _, poles = control.lqr(A, B, np.diag([radius**6, 0.0, 0.0]), np.array([[1.0]]))
    k = np.asarray(k).ravel()
    return np.array([k[0] / strength, k[1] / strength, k[2]]), np.asarray(poles)


def significant(x: float, digits: int) -> float:
    """x rounded to `digits` significant decimal digits (0 stays 0)."""
    return float(f"{float(x):.{digits}g}")


def subject_gains(parameters: dict) -> dict[str, float]:
    """{K_p, K_v, K_a} for a subject given by its human_hand parameters (missing ones at
    the FMU's defaults)."""
    values = tuple(float(parameters.get(name, reference()[name])) for name in DEPENDS_ON)
    return dict(_designed(values))


@lru_cache(maxsize=4096)
def _designed(values: tuple) -> tuple:
    mass, strength, delay = values
    K, _ = design(mass=mass, strength=strength, delay=delay)
    return tuple(zip(GAINS, map(float, K)))


def closed_loop_polynomial(K, strength: float) -> np.ndarray:
    """Coefficients of the FMU's closed loop on its design mass: [1, K_a, s K_v, s K_p]."""
    return np.array([1.0, K[2], strength * K[1], strength * K[0]])
