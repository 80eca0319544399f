"""The two humans of one subject (human_hand in limb-impedance mode)."""
from __future__ import annotations

import math

from orchestrator.experiments.paper_b.intention import fig10, path_lap_time_for

from .data import PATH

# Synthetic, scaled on body mass (muscle cross-section grows with it): the hand's static
# stiffness in the horizontal plane is 300-700 N/m along its major axis and about half
# across (Mussa-Ivaldi, Hogan and Bizzi, J. Neurosci. 5, 1985); its damping is about
# 0.04 s times the stiffness (Tsuji et al., Biol. Cybern. 72, 1995: B = 5-20 N.s/m). The
# variable stiffness of co-contraction: +-20 % around K, at 0.2-0.6 Hz.
K_PER_KG = (6.0, 4.5)          # N/m per kg of body mass: forward (x), lateral (y)
B_OVER_K = 0.04                # s
STIFFNESS_VARIATION = 0.2
STIFFNESS_VARIATION_FREQUENCY = 0.4
# Paper B Fig. 10 gives F_d and the completion time of subjects 1, 3 and 5 (the
# experiments' data file); subjects 2 and 4, whom the paper does not show, get the mean of
# their neighbours' (synthetic), and the reference man subject 1's.
NEIGHBOURS = {"subject2": ("subject1", "subject3"), "subject4": ("subject3", "subject5")}


def intention(name: str) -> tuple[list[float], list[float], float]:
    """fd_a, fd_b (N, N/s) and the completion time (s) of one subject."""
    shown, rate = fig10()
    if name == "reference":
        name = "subject1"
    if name in shown:
        return list(shown[name][0]), list(rate), shown[name][1]
    (fa, ta), (fb, tb) = (shown[s] for s in NEIGHBOURS[name])
    return [0.5 * (x + y) for x, y in zip(fa, fb)], list(rate), 0.5 * (ta + tb)


def human_tables(subject, centre_hand, start_offset, cuff_r) -> dict:
    W = subject["weight"]
    K = [K_PER_KG[0] * W, K_PER_KG[1] * W]
    B = [B_OVER_K * k for k in K]
    seed = 40 + int(subject["name"][-1])
    common = {"mode": 1, "limb_stiffness": K, "limb_damping": B, "stiffness_variation": STIFFNESS_VARIATION,
              "stiffness_variation_frequency": STIFFNESS_VARIATION_FREQUENCY, "prediction": False}
    fd_a, fd_b, t_c = intention(subject["name"])
    left = {**common, "seed": seed, "fd_a": fd_a, "fd_b": fd_b,
            "path_centre": list(centre_hand[:2]), "path_radius": PATH["radius"],
            "path_phase0": math.atan2(start_offset[1], start_offset[0]), "path_lap_time": path_lap_time_for(fd_a, fd_b, t_c),
            "path_laps": 1}
    right = {**common, "seed": seed + 10, "fd_a": [0.0, 0.0], "fd_b": [0.0, 0.0], "path_centre": list(cuff_r[:2]),
             "path_radius": 0.0, "path_laps": 0}
    return {"human_left": left, "human_right": right, "_t_c": t_c}
