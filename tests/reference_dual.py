"""exo_dual's references: its C arms and relative kinematics through ctypes, and an
independent monolithic model of the whole plant on pinocchio, written from the
equations in fmus/exo_arm/dual.c's header and doc.html:

    per arm:  M q'' + C q' + G = sat(tau) - tau_f(q') + tau_stop + J_cuff^T f_cuff + tau_contact
    per hand: m_h x_hand'' = u - f_cuff + m_h g,  f_cuff = K_c (x_hand - x) + B_c (x_hand' - x')
    contact:  x_co = R_b^T (p - p_b), d = -x_co,z; on the board's face (0 < d < thickness,
              |x_co,xy| <= radius): F_n = max(0, k d - c x_co,z'), F_t = -mu F_n v / sqrt(v.v + v_eps^2),
              v = x_co,xy'; f = R_b [F_t, F_n] on the pen at p, -f on the board at p.

Pinocchio reads the two URDFs itself (the board's fixed link merges into the right arm's
last body); the parameter values are the variable table's defaults, as reference_arm.py
reads them."""
from __future__ import annotations

import ctypes
import subprocess

import numpy as np
import pinocchio as pin
import pytest

from conftest import BUILD, ROOT, fmugen
from reference_arm import joint_torque

ARM_DIR = ROOT / "fmus" / "exo_arm"
LIB = BUILD / "testlib" / "exo_dual_relkin.so"
LIB_SOURCES = [ROOT / "tests" / "c" / "dual_testlib.c", ROOT / "fmus" / "common" / "relkin.c"] + [
    ARM_DIR / f for f in ("chain_left.c", "chain_right.c", "dual_arms.c")]
# the Makefile's warning flags (WARN)
CFLAGS = ["-std=c99", "-D_POSIX_C_SOURCE=200809L", "-Wall", "-Wextra", "-Wpedantic", "-Werror", "-O2", "-fPIC",
          "-shared"]


def cross(a, b):
    """a x b for 3-vectors (numpy's cross is slow on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def defaults() -> dict[str, np.ndarray]:
    model = fmugen.load_model(ARM_DIR / "variables.toml", "exo_dual")
    return {v.name: np.array(v.start, dtype=float).reshape(v.dims or ()) for v in model.variables if v.start}


def urdfs() -> tuple[str, str]:
    variant = fmugen.read_table(ARM_DIR / "variables.toml")["variants"]["exo_dual"]
    return str(ARM_DIR / variant["urdf_left"]), str(ARM_DIR / variant["urdf_right"])


def _ptr(a):
    return a.ctypes.data_as(ctypes.POINTER(ctypes.c_double))


def build_lib() -> ctypes.CDLL:
    """Compile the library against exo_dual's generated header when a source is newer."""
    header = BUILD / "gen" / "exo_dual" / "model_vars.h"
    if not header.exists():
        pytest.fail(f"{header} is missing: run `make fmus` first")
    deps = LIB_SOURCES + [header] + list(ARM_DIR.glob("*.h"))
    if not LIB.exists() or LIB.stat().st_mtime < max(p.stat().st_mtime for p in deps):
        LIB.parent.mkdir(parents=True, exist_ok=True)
        cmd = ["cc", *CFLAGS, f"-I{header.parent}", f"-I{ROOT / 'fmus' / 'common'}", f"-I{ARM_DIR}", "-o",
               str(LIB), *map(str, LIB_SOURCES), "-lm"]
        proc = subprocess.run(cmd, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
    return ctypes.CDLL(str(LIB))


class DualLib:
    """The FMU's own arms and relative kinematics, set up from the variable table's defaults."""

    def __init__(self, params: dict | None = None):
        self.lib = build_lib()
        nA, nB = ctypes.c_int(), ctypes.c_int()
        self.n = self.lib.tl_dims(ctypes.byref(nA), ctypes.byref(nB))
        self.nA, self.nB = nA.value, nB.value
        self.lib.tl_size.restype = ctypes.c_size_t
        self.handle = ctypes.create_string_buffer(self.lib.tl_size())
        p = params or defaults()
        arrays = [np.ascontiguousarray(p[k], dtype=float) for k in
                  ("joint.origin_xyz", "joint.origin_rpy", "joint.axis", "link.mass", "link.com", "link.inertia",
                   "arm.cuff_offset", "pen_xyz", "pen_rpy", "board_xyz", "board_rpy")]
        rest = [np.ascontiguousarray(p[k], dtype=float) for k in ("board_com", "board_inertia", "gravity")]
        self.lib.tl_setup.argtypes = [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_double)] * 11 + \
            [ctypes.c_double] + [ctypes.POINTER(ctypes.c_double)] * 3
        self._keep = arrays + rest
        assert self.lib.tl_setup(self.handle, *map(_ptr, arrays), float(p["board_mass"]), *map(_ptr, rest)) == 0

    def arms(self, q, qd):
        nA, nB = self.nA, self.nB
        out = {"ML": np.zeros((nA, nA)), "nleL": np.zeros(nA), "cuffL": np.zeros(3), "JcL": np.zeros((3, nA)),
               "MR": np.zeros((nB, nB)), "nleR": np.zeros(nB), "cuffR": np.zeros(3), "JcR": np.zeros((3, nB))}
        q, qd = np.ascontiguousarray(q, float), np.ascontiguousarray(qd, float)
        self.lib.tl_arms(self.handle, _ptr(q), _ptr(qd), *map(_ptr, out.values()))
        return out

    def frames(self, q, qd):
        nA, nB, n = self.nA, self.nB, self.n
        out = {"pen_p": np.zeros(3), "pen_R": np.zeros((3, 3)), "board_p": np.zeros(3), "board_R": np.zeros((3, 3)),
               "JA": np.zeros((6, nA)), "JB": np.zeros((6, nB)), "JAd": np.zeros((6, nA)), "JBd": np.zeros((6, nB)),
               "JR": np.zeros((6, n)), "JRd": np.zeros((6, n)), "x_co": np.zeros(3), "a_co": np.zeros(3),
               "h": np.zeros(3), "Jh": np.zeros((3, n))}
        q, qd = np.ascontiguousarray(q, float), np.ascontiguousarray(qd, float)
        self.lib.tl_frames(self.handle, _ptr(q), _ptr(qd), *map(_ptr, out.values()))
        return out

    def omega(self, q, idx1, idx2, tol=1e-13, max_iter=50):
        q = np.ascontiguousarray(q, float).copy()
        i1, i2 = (np.ascontiguousarray(i, dtype=np.int32) for i in (idx1, idx2))
        p = ctypes.POINTER(ctypes.c_int)
        it = self.lib.tl_omega(self.handle, _ptr(q), i1.ctypes.data_as(p), i2.ctypes.data_as(p),
                               ctypes.c_double(tol), max_iter)
        return it, q

    def partition_A(self, q, idx1, idx2):
        A = np.zeros((self.n, self.n - 3))
        q = np.ascontiguousarray(q, float)
        i1, i2 = (np.ascontiguousarray(i, dtype=np.int32) for i in (idx1, idx2))
        p = ctypes.POINTER(ctypes.c_int)
        assert self.lib.tl_partition_A(self.handle, _ptr(q), i1.ctypes.data_as(p), i2.ctypes.data_as(p), _ptr(A)) == 0
        return A


class PinArms:
    """The two arms as pinocchio builds them from the URDFs, with their named frames."""

    def __init__(self, gravity=None):
        left, right = urdfs()
        self.L, self.R = pin.buildModelFromUrdf(left), pin.buildModelFromUrdf(right)
        if gravity is not None:
            self.L.gravity.linear = np.asarray(gravity, float)
            self.R.gravity.linear = np.asarray(gravity, float)
        self.dL, self.dR = self.L.createData(), self.R.createData()
        self.nA, self.nB = self.L.nq, self.R.nq
        self.cuffL = self.L.getFrameId("cuff", pin.BODY)
        self.cuffR = self.R.getFrameId("cuff", pin.BODY)
        self.pen = self.L.getFrameId("pen_tip", pin.BODY)
        self.board = self.R.getFrameId("board", pin.BODY)

    def placements(self, q):
        qL, qR = q[:self.nA], q[self.nA:]
        pin.framesForwardKinematics(self.L, self.dL, qL)
        pin.framesForwardKinematics(self.R, self.dR, qR)
        return self.dL.oMf[self.pen].copy(), self.dR.oMf[self.board].copy()

    def relative(self, q):
        """Paper B's chi_co and the relative rotation A_o^T A_c from frame placements."""
        pen, board = self.placements(q)
        return board.rotation.T @ (pen.translation - board.translation), board.rotation.T @ pen.rotation


class ReferenceDual:
    """The monolithic model: state [q, q', x_hand, x_hand'] (no sensor lag)."""

    def __init__(self, overrides: dict | None = None):
        self.p = defaults()
        self.p.update({k: np.asarray(v, dtype=float) for k, v in (overrides or {}).items()})
        self.arms = PinArms(self.p["gravity"])
        self.nA, self.nB = self.arms.nA, self.arms.nB
        self.n, self.m = self.nA + self.nB, 6

    def initial_state(self):
        """At rest at joint.q0, each hand on its cuff (plus hand_offset0)."""
        q0, qd0 = self.p["joint.q0"], self.p["joint.qd0"]
        if np.any(qd0):
            raise NotImplementedError("the reference starts at rest")
        a = self.arms
        a.placements(q0)
        xh = np.concatenate([a.dL.oMf[a.cuffL].translation, a.dR.oMf[a.cuffR].translation])
        return np.concatenate([q0, qd0, xh + self.p["hand_offset0"], np.zeros(6)])

    def contact(self, q, qd):
        """x_co, its rate, the contact force on the pen (world) at p, and (F_n, F_t, touching)."""
        a, p = self.arms, self.p
        qL, qR, vL, vR = q[:self.nA], q[self.nA:], qd[:self.nA], qd[self.nA:]
        pin.forwardKinematics(a.L, a.dL, qL, vL)
        pin.forwardKinematics(a.R, a.dR, qR, vR)
        pin.updateFramePlacements(a.L, a.dL)
        pin.updateFramePlacements(a.R, a.dR)
        pen, board = a.dL.oMf[a.pen], a.dR.oMf[a.board]
        tip = pen.translation
        v_tip = pin.getFrameVelocity(a.L, a.dL, a.pen, pin.LOCAL_WORLD_ALIGNED).linear
        vb = pin.getFrameVelocity(a.R, a.dR, a.board, pin.LOCAL_WORLD_ALIGNED)
        v_board = vb.linear + cross(vb.angular, tip - board.translation)
        Rb = board.rotation
        x_co = Rb.T @ (tip - board.translation)
        xd_co = Rb.T @ (v_tip - v_board)
        depth = -x_co[2]
        touching = 0 < depth < p["board_thickness"] and np.hypot(x_co[0], x_co[1]) <= p["board_radius"]
        fn = max(0.0, p["contact_stiffness"] * depth - p["contact_damping"] * xd_co[2]) if touching else 0.0
        v = xd_co[:2]
        ft = -p["contact_friction"] * fn * v / np.sqrt(v @ v + p["contact_friction_velocity"] ** 2)
        return x_co, xd_co, Rb @ np.array([ft[0], ft[1], fn]), tip, (fn, ft, touching)

    def rhs(self, s, tau_cmd, u):
        a, p, n, nA = self.arms, self.p, self.n, self.nA
        q, qd, xh, xdh = s[:n], s[n:2 * n], s[2 * n:2 * n + 6], s[2 * n + 6:2 * n + 12]
        _, _, f_pen, tip, _ = self.contact(q, qd)  # leaves both arms' kinematics at (q, qd) in a.dL, a.dR
        tau = joint_torque(p, q, qd, tau_cmd)
        qdd, f_cuffs = [], []
        for side, (model, data, fid, sl, contact) in enumerate(((a.L, a.dL, a.cuffL, slice(0, nA), f_pen),
                                                                 (a.R, a.dR, a.cuffR, slice(nA, n), -f_pen))):
            J = pin.computeFrameJacobian(model, data, q[sl], fid, pin.LOCAL_WORLD_ALIGNED)[:3]
            x = data.oMf[fid].translation
            f_cuff = p["cuff_stiffness"] * (xh[3 * side:3 * side + 3] - x) + \
                p["cuff_damping"] * (xdh[3 * side:3 * side + 3] - J @ qd[sl])
            f_cuffs.append(f_cuff)
            last = model.njoints - 1
            Mi = data.oMi[last]
            fext = [pin.Force.Zero() for _ in range(model.njoints)]
            wrench = np.zeros(6)
            for f, at in ((f_cuff, x), (contact, tip)):
                fl = Mi.rotation.T @ f
                wrench += np.concatenate([fl, cross(Mi.rotation.T @ (at - Mi.translation), fl)])
            fext[last] = pin.Force(wrench[:3], wrench[3:])
            qdd.append(pin.aba(model, data, q[sl], qd[sl], tau[sl], fext))
        f_cuff = np.concatenate(f_cuffs)
        xddh = (u - f_cuff) / p["hand_mass"] + np.tile(p["gravity"], 2)
        return np.concatenate([qd, *qdd, xdh, xddh])
