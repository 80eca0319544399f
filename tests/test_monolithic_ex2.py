"""EX2 co-simulated against one monolithic scipy solve of the same equations.

The monolithic model is written separately from the FMUs: pinocchio's ABA with the cuff,
hand and friction (reference_arm.py), the region BLF law of paper A (the Reference of
test_blf_controller.py) sampled at 1 kHz with zero-order hold as the FMU is, and the
human's A(1) muscle law as one continuous ODE (u' = -K_a u + m(-K_p e - K_v e' + K_a a))
whose perceived target is the 1 kHz sample one visual delay old, extrapolated over the
delay, as the human_hand FMU's README states. The arm, hand and muscle states are
integrated together by DOP853 between the controller's samples. Noise is off, so the
run is deterministic; the target's samples come from the target FMU (a signal, not a
dynamic part). The deviation is documented in orchestrator/README.md."""
import numpy as np
from fmpy import read_model_description
from scipy.integrate import solve_ivp

from conftest import fmu_path
from orchestrator import experiments
from orchestrator.cosim import scenario
from reference_arm import ReferenceArm
from test_blf_controller import Reference

SECONDS = 20.0
H = 1e-3
TOLERANCE = 1e-4  # m, the goal for the end-effector deviation over 20 s


def fmu_starts(name: str) -> dict:
    out = {}
    for v in read_model_description(str(fmu_path(name))).modelVariables:
        if v.start is not None and v.type in ("Real", "Integer", "Boolean"):
            out[v.name] = v.start
    return out


def vector(starts, base):
    return [float(starts[k]) for k in sorted((k for k in starts if k.startswith(base + "[")),
                                             key=lambda k: int(k[len(base) + 1:-1]))]


def noiseless_ex2():
    sc = scenario.load("EX2").with_overrides({
        **{f"instances.{h}.parameters.{k}": 0.0 for h in ("human_a", "human_b")
           for k in ("visual_noise", "motor_noise", "tremor_amplitude")},
        "scenario.stop_time": SECONDS, "record.signals": ["target.td", "target.tdd"]})
    result = experiments.run(sc, progress=False)
    return sc, result


def monolithic(sc, result):
    human = {**fmu_starts("human_hand"), **result.metadata["parameters"]["human_a"]}
    ctrl_starts = {**fmu_starts("blf_controller"), **result.metadata["parameters"]["ctrl_a"]}
    p = {k: float(v) if not isinstance(v, bool) else v for k, v in ctrl_starts.items() if "[" not in k}
    for base in ("model_l", "theta0", "gravity", "K_s", "tau_max", "B_d", "K_d", "K_p", "K_v", "K1", "K2",
                 "Gamma", "M_d"):
        p[base] = vector(ctrl_starts, base)
    p["mode"], p["N"] = int(p["mode"]), int(p["N"])
    ctrl = Reference(p)
    arm = ReferenceArm("exo_arm", {"joint.q0": [0.49731232, 1.56130958]})
    target = np.column_stack([result.trace["target.t"], result.trace["target.td"],
                              result.trace["target.tdd"]])
    delay = int(round(float(human["visual_delay"]) / H))
    D = delay * H if human["prediction"] else 0.0
    Kp, Kv, Ka, m, strength = (float(human[k]) for k in ("K_p", "K_v", "K_a", "design_mass", "strength"))

    def rhs(t, y, tau, pk, vk, ak):
        s, ucmd = y[:8], y[8:]
        xh, xdh = s[4:6], s[6:8]
        du = -Ka * ucmd + m * (-Kp * (xh - pk) - Kv * (xdh - vk) + Ka * ak)
        return np.concatenate([arm.rhs(s, tau, strength * ucmd), du])

    y = np.concatenate([arm.initial_state(), np.zeros(2)])
    x_ee = np.empty((len(target), 2))
    for k in range(len(target) - 1):
        q, qd = y[:2], y[2:4]
        x_ee[k] = arm.ee(q, qd)[0][:2]
        f_sensor = arm.cuff_force(y[:8])
        u_ctrl = np.concatenate([q, qd, f_sensor, target[k, :2], target[k, 2:4], target[k, 4:6]])
        tau = ctrl.compute(u_ctrl, k * H)[0][:2]
        ctrl.step(u_ctrl, k * H, H)
        seen = target[max(k - delay, 0)]
        pk = seen[:2] + D * seen[2:4] + 0.5 * D * D * seen[4:6]
        vk, ak = seen[2:4] + D * seen[4:6], seen[4:6]
        y = solve_ivp(rhs, (k * H, (k + 1) * H), y, method="DOP853", rtol=1e-10, atol=1e-12,
                      args=(tau, pk, vk, ak)).y[:, -1]
    x_ee[-1] = arm.ee(y[:2], y[2:4])[0][:2]
    return x_ee


def test_ex2_cosimulation_matches_the_monolithic_solve():
    sc, result = noiseless_ex2()
    x_mono = monolithic(sc, result)
    x_cosim = result.trace["arm_a.x"]
    deviation = np.max(np.linalg.norm(x_cosim - x_mono, axis=1))
    print(f"EX2 co-simulation vs monolithic: max end-effector deviation {deviation:.3e} m over {SECONDS} s")
    assert deviation <= TOLERANCE
    # and the comparison can fail: the co-simulation is far from a run without the human
    assert np.max(np.abs(x_cosim - x_cosim[0])) > 100 * deviation
