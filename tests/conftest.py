"""Shared fixtures: paths to the built FMUs and libraries, and the URDF reference."""
from __future__ import annotations

import ctypes
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import Phase, settings

ROOT = Path(__file__).resolve().parent.parent
# `make mutants` (tools/mutants.py sets EXO_COSIM_MUTANTS) asks a property only whether it
# fails: its shrinking to the smallest example would take minutes per killed mutant
settings.register_profile("mutants", phases=[Phase.explicit, Phase.reuse, Phase.generate, Phase.target])
if os.environ.get("EXO_COSIM_MUTANTS"):
    settings.load_profile("mutants")
# the Makefile's build folder (`make test-latest` builds into another one and says so)
BUILD = Path(os.environ.get("EXO_COSIM_BUILD_DIR", ROOT / "build")).resolve()

sys.path.insert(0, str(ROOT / "fmus" / "common"))
import fmugen  # noqa: E402,F401  (re-exported to the tests)


def _fmu_variants() -> dict[str, str]:
    """variant -> folder, from the Makefile's FMU_VARIANTS (made from the variable tables)."""
    # a make running this conftest (make test) must not hand its jobserver or flags down
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MFLAGS", "MAKELEVEL")}
    proc = subprocess.run(["make", "-s", "--no-print-directory", "print-variants"], cwd=ROOT, env=env,
                          capture_output=True, text=True)
    if proc.returncode != 0 or not proc.stdout.split():
        raise RuntimeError(f"`make -s print-variants` failed in {ROOT}: {proc.stderr.strip()}")
    return dict(item.split(":", 1) for item in proc.stdout.split())


FOLDER = _fmu_variants()
ALL_FMUS = list(FOLDER)
# variant -> URDF (relative to fmus/exo_arm), from the arm's variable table: the single-chain
# arms (a variant of two chains, such as exo_dual, names its URDFs otherwise and has its own tests)
_ARM_TABLE = fmugen.read_table(ROOT / "fmus" / "exo_arm" / "variables.toml")
ARM_VARIANTS = {name: _ARM_TABLE["variants"][name]["urdf"] for name, folder in FOLDER.items()
                if folder == "exo_arm" and "urdf" in _ARM_TABLE["variants"].get(name, {})}
ARM_FMUS = list(ARM_VARIANTS)


def _load_urdf_chain():
    spec = importlib.util.spec_from_file_location("urdf_chain", ROOT / "fmus" / "exo_arm" / "urdf_chain.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["urdf_chain"] = module
    spec.loader.exec_module(module)
    return module


urdf_chain = _load_urdf_chain()


def vector_params(params: dict) -> dict:
    """FMU parameter names for a dict that may hold vectors: {"K_s": [1, 2]} gives
    {"K_s[1]": 1.0, "K_s[2]": 2.0}; scalars pass through."""
    out = {}
    for key, value in params.items():
        if isinstance(value, (list, tuple, np.ndarray)):
            out.update({f"{key}[{i + 1}]": float(x) for i, x in enumerate(value)})
        else:
            out[key] = value
    return out


def blf_dual_point(seed: int) -> dict[str, float]:
    """blf_dual's inputs at a generic state where its law runs: dense kinematics (a sparse
    Jacobian hides dependencies) with dh/dq2 and J_1 well conditioned, e1 and e2 well
    inside their bounds (|e1| < 7 mm against 30, |e2| < 0.3 rad/s against 1.06)."""
    from paper_reference.bimanual_law import partition_A
    rng = np.random.default_rng(seed)
    while True:
        Jh, Jt = rng.normal(0, 1, (3, 5)), rng.normal(0, 0.3, (2, 5))
        A = partition_A(Jh, [1, 2], [0, 3, 4])
        if np.linalg.cond(Jh[:, [0, 3, 4]]) < 20 and np.linalg.svd(Jt @ A, compute_uv=False)[-1] > 0.2:
            break
    e1, xd_ref, x_ref = rng.uniform(-0.005, 0.005, 2), rng.normal(0, 0.02, 2), rng.normal(0, 0.05, 2)
    c1 = np.cos(np.pi * (e1 @ e1) / (2 * 0.03 ** 2)) ** 2
    theta = np.linalg.solve(Jt @ A, -c1 * np.array([27.45, 25.8]) * e1 + xd_ref)
    qd = rng.normal(0, 0.2, 5)
    qd[[1, 2]] = theta + rng.uniform(-0.2, 0.2, 2)
    point = {f"qd[{i + 1}]": qd[i] for i in range(5)}
    point.update({f"x_ref[{i + 1}]": x_ref[i] for i in range(2)})
    point.update({f"x_task[{i + 1}]": x_ref[i] + e1[i] for i in range(2)})
    point.update({f"xd_ref[{i + 1}]": xd_ref[i] for i in range(2)})
    point.update({f"constraint_jacobian[{r + 1},{k + 1}]": Jh[r, k] for r in range(3) for k in range(5)})
    point.update({f"task_jacobian[{r + 1},{k + 1}]": Jt[r, k] for r in range(2) for k in range(5)})
    point.update({f"constraint[{r + 1}]": h for r, h in enumerate(rng.normal(0, 0.01, 3))})
    return {**point, "lambda": float(rng.normal(-2, 0.3))}


def fmu_path(name: str, fmi_version: int = 2) -> Path:
    """A built FMU: its FMI 2.0 archive, or its FMI 3.0 one (build/fmus/fmi3/)."""
    path = BUILD / "fmus" / ("fmi3" if fmi_version == 3 else "") / f"{name}.fmu"
    if not path.exists():
        pytest.fail(f"{path} is missing: run `make fmus` first")
    return path


def fmu3_path(name: str) -> Path:
    return fmu_path(name, 3)


def urdf_path(variant: str) -> Path:
    return ROOT / "fmus" / "exo_arm" / ARM_VARIANTS[variant]


class ChainLib:
    """The C dynamics of one arm variant, through ctypes."""

    def __init__(self, variant: str, gravity=(0.0, 0.0, -9.81)):
        path = BUILD / "testlib" / f"{variant}_chain.so"
        if not path.exists():
            pytest.fail(f"{path} is missing: run `make testlibs` first")
        self.lib = ctypes.CDLL(str(path))
        self.n = self.lib.tl_dof()
        self.lib.tl_chain_size.restype = ctypes.c_size_t
        self.handle = ctypes.create_string_buffer(self.lib.tl_chain_size())
        joints, links, tip = urdf_chain.read_chain(urdf_path(variant))
        arrays = [np.array([j.origin_xyz for j in joints]), np.array([j.origin_rpy for j in joints]),
                  np.array([j.axis for j in joints]), np.array([l.mass for l in links]),
                  np.array([l.com for l in links]), np.array([l.inertia for l in links]),
                  np.array(tip), np.array(gravity, dtype=float)]
        assert self.lib.tl_setup(self.handle, *[self._ptr(a) for a in arrays]) == 0
        self.planar = bool(self.lib.tl_planar(self.handle))

    @staticmethod
    def _ptr(a: np.ndarray):
        a = np.ascontiguousarray(a, dtype=np.float64)
        return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))

    def eval(self, q, qd, tau, f_ee):
        n = self.n
        out = {"M": np.zeros((n, n)), "nle": np.zeros(n), "qdd": np.zeros(n), "qdd_spatial": np.zeros(n),
               "J": np.zeros((3, n)),
               "jdqd": np.zeros(3), "pe": np.zeros(3)}
        ins = [np.ascontiguousarray(v, dtype=np.float64) for v in (q, qd, tau, f_ee)]
        self.lib.tl_eval(self.handle, *[self._ptr(v) for v in ins],
                         *[o.ctypes.data_as(ctypes.POINTER(ctypes.c_double)) for o in out.values()])
        return out
