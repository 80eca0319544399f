"""Paper B's intention and the lap it draws (human_hand in limb-impedance mode, model.c):
the intention is F_d(t) = fd_a + fd_b t, and the phase of X_e on the drawn circle advances
at 2 pi |F_d(t)| / (path_lap_time x 1 N). So path_lap_time is the lap's duration at
|F_d| = 1 N; ``lap_duration`` gives a subject's lap from it, and ``path_lap_time_for``
the path_lap_time that makes a lap take a given time (the subjects file's, from Fig. 10)."""
from __future__ import annotations

import numpy as np

from ..experiment import paper_data

MAX_LAP = 600.0  # s: a lap longer than this is an intention that hardly moves


def fig10() -> tuple[dict[str, tuple[list[float], float]], list[float]]:
    """Paper B Fig. 10: {subject: (fd_a, completion time)} and the rate fd_b."""
    data = paper_data("paper_b")
    intention = dict(data["fig_10_intention"])
    rate = intention.pop("rate")
    return {s: (fd_a, data["fig_10"][s]) for s, fd_a in intention.items()}, rate


def lap_duration(human: dict, varying: bool) -> float:
    """The time X_e takes to go once round: the human's fd_a, fd_b (with ``varying``) and
    path_lap_time, integrated at 1 ms (the FMU's step)."""
    fd_a, fd_b = np.asarray(human["fd_a"], float), np.asarray(human["fd_b"], float) if varying else np.zeros(2)
    t, phase, h = 0.0, 0.0, 1e-3
    while phase < 2 * np.pi:
        if t > MAX_LAP:
            raise ValueError(f"the intention F_d = {fd_a.tolist()} + {fd_b.tolist()} t does not go round the "
                             f"circle in {MAX_LAP:.0f} s")
        phase += h * 2 * np.pi / human["path_lap_time"] * np.hypot(*(fd_a + fd_b * (t + 0.5 * h)))
        t += h
    return t


def path_lap_time_for(fd_a, fd_b, completion_time: float) -> float:
    """The path_lap_time that makes one lap take ``completion_time``: the integral of
    |F_d(t)| / (1 N) over it (Simpson's rule on 2000 intervals)."""
    t = np.linspace(0.0, completion_time, 2001)
    f = np.hypot(fd_a[0] + fd_b[0] * t, fd_a[1] + fd_b[1] * t)
    return float((completion_time / 6000.0) * (f[0] + f[-1] + 4 * f[1:-1:2].sum() + 2 * f[2:-1:2].sum()))
