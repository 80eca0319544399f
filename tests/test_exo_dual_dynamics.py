"""exo_dual's two chains against pinocchio, each arm built by pinocchio from its own URDF
(the board's fixed link merged into the right arm by pinocchio's parser, not by our
dual_setup): M, C qd + G, the cuff Jacobians, the pen and board frames and their
frame Jacobians, on 1000 random states."""
import numpy as np
import pinocchio as pin

from reference_dual import DualLib, PinArms, defaults

N_STATES = 1000
# rounding: measured worst 1.2e-15 (M), 2.3e-15 (C qd + G), 6e-16 (J); a wrong term is
# off by 1e-3 or more. The issue asks for 1e-9; this bound is at rounding level.
REL_TOL = 1e-12
GRAVITY = (1.3, -2.1, -9.81)  # components in every direction, so that G(q) is exercised


def rel_err(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


def test_both_chains_match_pinocchio():
    p = defaults()
    p["gravity"] = np.array(GRAVITY)
    ours = DualLib(p)
    ref = PinArms(GRAVITY)
    nA, nB = ref.nA, ref.nB
    assert (ours.nA, ours.nB) == (nA, nB) == (3, 2)
    # pinocchio kept every mass, and merged the board into the right arm's last body
    np.testing.assert_allclose(ref.R.inertias[nB].mass, p["link.mass"][-1] + p["board_mass"], rtol=1e-15)
    rng = np.random.default_rng(20261214)
    worst = {k: 0.0 for k in ("ML", "nleL", "JcL", "cuffL", "MR", "nleR", "JcR", "cuffR",
                              "pen_p", "pen_R", "board_p", "board_R", "JA", "JB")}
    for _ in range(N_STATES):
        q = rng.uniform(-np.pi, np.pi, nA + nB)
        qd = rng.normal(0.0, 2.0, nA + nB)
        got = {**ours.arms(q, qd), **ours.frames(q, qd)}
        want = {}
        for side, model, data, sl in (("L", ref.L, ref.dL, slice(0, nA)), ("R", ref.R, ref.dR, slice(nA, None))):
            M = pin.crba(model, data, q[sl])
            want[f"M{side}"] = np.triu(M) + np.triu(M, 1).T
            want[f"nle{side}"] = pin.nonLinearEffects(model, data, q[sl], qd[sl])
            fid = ref.cuffL if side == "L" else ref.cuffR
            pin.framesForwardKinematics(model, data, q[sl])
            want[f"cuff{side}"] = data.oMf[fid].translation
            want[f"Jc{side}"] = pin.computeFrameJacobian(model, data, q[sl], fid, pin.LOCAL_WORLD_ALIGNED)[:3]
        pen, board = ref.placements(q)
        want.update(pen_p=pen.translation, pen_R=pen.rotation, board_p=board.translation, board_R=board.rotation,
                    JA=pin.computeFrameJacobian(ref.L, ref.dL, q[:nA], ref.pen, pin.LOCAL_WORLD_ALIGNED),
                    JB=pin.computeFrameJacobian(ref.R, ref.dR, q[nA:], ref.board, pin.LOCAL_WORLD_ALIGNED))
        for key in worst:
            worst[key] = max(worst[key], rel_err(got[key], want[key]))
    print({k: f"{v:.1e}" for k, v in worst.items()})
    for key, err in worst.items():
        assert err < REL_TOL, f"{key} differs from pinocchio by {err:.3e} (relative)"
