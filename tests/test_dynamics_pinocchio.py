"""The C rigid-body algorithms against pinocchio on the same URDFs."""
import numpy as np
import pinocchio as pin
import pytest

from conftest import ARM_VARIANTS, ChainLib, urdf_chain, urdf_path

N_STATES = 1000
# rounding: measured worst 2.7e-14 (forward dynamics with an end-effector force), a wrong
# term is off by 1e-3 or more; the bound is at rounding level, not a margin on an effect
REL_TOL = 1e-12
# a gravity with components in every direction, so that G(q) is exercised on both arms
GRAVITY = (1.3, -2.1, -9.81)


def rel_err(a, b):
    return np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300)


@pytest.fixture(params=list(ARM_VARIANTS))
def arm(request):
    variant = request.param
    model = pin.buildModelFromUrdf(str(urdf_path(variant)))
    model.gravity.linear = np.array(GRAVITY)
    return variant, model, ChainLib(variant, gravity=GRAVITY)


def test_pinocchio_read_every_inertial(arm):
    """Pinocchio drops a malformed <inertial> silently; check it kept every mass."""
    variant, model, _ = arm
    _, links, _ = urdf_chain.read_chain(urdf_path(variant))
    np.testing.assert_array_equal([model.inertias[i + 1].mass for i in range(len(links))],
                                  [link.mass for link in links])


def test_dynamics_match_pinocchio(arm):
    variant, model, chain = arm
    data = model.createData()
    n = model.nq
    assert n == chain.n
    frame = model.getFrameId("cuff", pin.BODY)
    tip = model.frames[frame].placement.translation
    rng = np.random.default_rng(20261212)
    worst = {k: 0.0 for k in ("M", "nle", "fd_fext", "aba_spatial_fext", "J", "jdqd", "pe")}
    for _ in range(N_STATES):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.normal(0.0, 2.0, n)
        tau = rng.normal(0.0, 5.0, n)
        f_ee = rng.normal(0.0, 20.0, 3)
        ours = chain.eval(q, qd, tau, f_ee)

        M = pin.crba(model, data, q)
        M = np.triu(M) + np.triu(M, 1).T
        nle = pin.nonLinearEffects(model, data, q, qd)
        pin.forwardKinematics(model, data, q)
        R = data.oMi[n].rotation
        f_local = R.T @ f_ee
        fext = [pin.Force.Zero() for _ in range(model.njoints)]
        fext[n] = pin.Force(f_local, np.cross(tip, f_local))
        qdd = pin.aba(model, data, q, qd, tau, fext)
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)[:3]
        pin.forwardKinematics(model, data, q, qd, np.zeros(n))
        pin.updateFramePlacements(model, data)
        jdqd = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED).linear
        pe = data.oMf[frame].translation

        for key, ref in (("M", M), ("nle", nle), ("fd_fext", qdd), ("aba_spatial_fext", qdd), ("J", J),
                         ("jdqd", jdqd), ("pe", pe)):
            mine = {"fd_fext": ours["qdd"], "aba_spatial_fext": ours["qdd_spatial"]}.get(key, ours.get(key))
            worst[key] = max(worst[key], rel_err(mine, ref))
    print(variant, {k: f"{v:.2e}" for k, v in worst.items()})
    for key, err in worst.items():
        assert err < REL_TOL, f"{variant}: {key} differs from pinocchio by {err:.3e} (relative)"


def test_planar_fast_path_is_chosen_exactly_for_planar_chains(arm):
    """The 2-DOF arm turns about z only (planar algorithms); the 5-DOF arm does not."""
    variant, _, chain = arm
    assert chain.planar == (variant == "exo_arm")


def test_mass_matrix_and_forward_dynamics_are_consistent(arm):
    """M qdd + C qd + G = tau + J^T f: the three C algorithms agree with each other."""
    _, _, chain = arm
    rng = np.random.default_rng(7)
    for _ in range(200):
        q, qd, tau = rng.uniform(-3, 3, chain.n), rng.normal(0, 2, chain.n), rng.normal(0, 5, chain.n)
        f = rng.normal(0, 10, 3)
        o = chain.eval(q, qd, tau, f)
        lhs = o["M"] @ o["qdd"] + o["nle"]
        rhs = tau + o["J"].T @ f
        assert np.max(np.abs(lhs - rhs)) <= 1e-13 * np.max(np.abs(rhs))  # rounding: measured 4.9e-15
        assert np.all(np.linalg.eigvalsh(o["M"]) > 0)
