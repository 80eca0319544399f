"""scenarios/paperB/plant_check.toml: paper B's plant with both humans in limb-impedance
mode, the pen pressed on the board by a joint PD law (no FMU offers one for five joints,
so this test drives the scenario's FMUs; tools/paperB_figures.py, which draws the
figure of docs/paperB-plant.md, holds the run). The contact force settles at paper B's
lambda_d = -2 N and the right arm's force sensor reads it."""
import importlib.util
import sys

import numpy as np

from conftest import ROOT


def test_lambda_settles_at_paper_b_target():
    spec = importlib.util.spec_from_file_location("paperB_figures", ROOT / "tools" / "paperB_figures.py")
    figures = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = figures
    spec.loader.exec_module(figures)
    run = figures.run_plant_check()
    t, lam, sensor = run["t"], run["lambda_n"], run["board_force[3]"]
    late = t > 0.5
    settled = t[np.argmax(np.abs(lam - figures.LAMBDA_D) < 0.05 * abs(figures.LAMBDA_D))]
    print(f"plant check: d_ref {1e3 * run['d_ref']:.2f} mm; lambda after 0.5 s {lam[late].min():.4f} .. "
          f"{lam[late].max():.4f} N (settled within 5 % at {settled:.3f} s); sensor - lambda "
          f"{np.max(np.abs(sensor[late] - lam[late])):.1e} N")
    assert run["contact"][t > 0.01].all(), "the pen must stay on the board"
    assert np.max(np.abs(lam[late] - figures.LAMBDA_D)) < 0.05  # measured 0.023 N
    assert settled < 0.5
    assert np.max(np.abs(sensor[late] - lam[late])) < 0.02  # the board's inertia, small at rest
