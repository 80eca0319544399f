"""EX2 co-simulated against monolithic scipy solves of the same equations.

The monolithic model is written separately from the FMUs: pinocchio's ABA with the cuff,
hand and friction (reference_arm.py), and paper A's region BLF law as written from the
paper (tests/paper_reference/region_blf.py), sampled at 1 kHz with zero-order hold as
the FMU is. Noise is off, so the runs are deterministic; the target's samples come from
the target FMU (a signal, not a dynamic part). The arm, hand (and muscle) states are
integrated together by DOP853 (rtol 1e-10) between the controller's samples.

Two references, two questions:
- **continuous human** (20 s): the human's A(1) muscle law as one continuous ODE,
  u' = -K_a u + m(-K_p e - K_v e' + K_a a), whose perceived target is the 1 kHz sample one
  visual delay old, extrapolated over the delay (human_hand's README). What the
  co-simulation costs against a truly monolithic model: measured 1.88e-5 m.
- **the master's exchange** (2 s): the human as the FMU documents it, sampled (its
  inputs held over each step, the exact decay toward the law's steady state), and every
  value exchanged when docs/time-and-stepping.md says Gauss-Seidel exchanges it: in the
  order target, arm, controller, human, each component reads its sources' latest
  outputs, which for those earlier in the order are already at t_{k+1}. Only RK4 against
  DOP853 remains: measured 3.9e-12 m. A master that steps each FMU before setting its
  inputs (a one-step input delay) is 7.9e-6 m off within 1 s; the continuous-human
  comparison alone moves only from 1.88e-5 to 2.23e-5 m with it (`make mutants`).

So the co-simulation's whole deviation from the monolithic solve is the human's sampling:
the exchange itself is exact to the integrator."""
import numpy as np
import pytest
from fmpy import read_model_description
from scipy.integrate import solve_ivp

from conftest import fmu_path
from orchestrator import experiments
from orchestrator.cosim import scenario
from paper_reference.region_blf import RegionBLF
from reference_arm import ReferenceArm

SECONDS = 20.0
H = 1e-3
# measured 1.88e-5 m over 20 s (the goal is 1e-4 m); bound 1.6x the measurement
TOLERANCE = 3e-5
EXCHANGE_SECONDS = 2.0
# measured 3.9e-12 m over 2 s (RK4 at 1 ms against DOP853); bound 2.6x the measurement
EXCHANGE_TOLERANCE = 1e-11


def fmu_starts(name: str) -> dict:
    out = {}
    for v in read_model_description(str(fmu_path(name))).modelVariables:
        if v.start is not None and v.type in ("Real", "Integer", "Boolean"):
            out[v.name] = (v.start in ("true", "1", True)) if v.type == "Boolean" else float(v.start)
    return out


def noiseless_ex2(seconds=SECONDS):
    sc = scenario.load("EX2").with_overrides({
        **{f"instances.{h}.parameters.{k}": 0.0 for h in ("human_a", "human_b")
           for k in ("visual_noise", "motor_noise", "tremor_amplitude")},
        "scenario.stop_time": seconds, "record.signals": ["target.td", "target.tdd"]})
    result = experiments.run(sc, progress=False)
    return sc, result


@pytest.fixture(scope="module")
def ex2():
    return noiseless_ex2()


class Setup:
    """What both references share: arm_a's parameters, ctrl_a's law, human_a's gains."""

    def __init__(self, result):
        self.human = {**fmu_starts("human_hand"), **result.metadata["parameters"]["human_a"]}
        params = {**fmu_starts("blf_controller"), **result.metadata["parameters"]["ctrl_a"]}
        self.ctrl = RegionBLF(params)
        arm = result.metadata["parameters"]["arm_a"]
        self.arm = ReferenceArm("exo_arm", {"joint.q0": [float(arm[f"joint[{i}].q0"]) for i in (1, 2)]})
        self.target = np.column_stack([result.trace["target.t"], result.trace["target.td"],
                                       result.trace["target.tdd"]])
        self.delay = int(round(float(self.human["visual_delay"]) / H))
        self.D = self.delay * H if self.human["prediction"] else 0.0
        self.Kp, self.Kv, self.Ka, self.m, self.strength = (
            float(self.human[k]) for k in ("K_p", "K_v", "K_a", "design_mass", "strength"))

    def perceived(self, seen):
        """The human's aim from a seen target sample, extrapolated over the delay."""
        D = self.D
        return seen[:2] + D * seen[2:4] + 0.5 * D * D * seen[4:6], seen[2:4] + D * seen[4:6], seen[4:6]

    def ctrl_inputs(self, y, row):
        return (y[:2], y[2:4], self.arm.cuff_force(y[:8]), row[:2], row[2:4], row[4:6])


def continuous_human(s: Setup, steps: int):
    arm, ctrl, target = s.arm, s.ctrl, s.target

    def rhs(t, y, tau, pk, vk, ak):
        state, ucmd = y[:8], y[8:]
        du = -s.Ka * ucmd + s.m * (-s.Kp * (state[4:6] - pk) - s.Kv * (state[6:8] - vk) + s.Ka * ak)
        return np.concatenate([arm.rhs(state, tau, s.strength * ucmd), du])

    y = np.concatenate([arm.initial_state(), np.zeros(2)])
    x_ee = np.empty((steps + 1, 2))
    for k in range(steps):
        x_ee[k] = arm.ee(y[:2], y[2:4])[0][:2]
        inputs = s.ctrl_inputs(y, target[k])
        tau = ctrl.law(*inputs)["tau"]
        ctrl.step(inputs, H)
        p, v, a = s.perceived(target[max(k - s.delay, 0)])
        y = solve_ivp(rhs, (k * H, (k + 1) * H), y, method="DOP853", rtol=1e-10, atol=1e-12,
                      args=(tau, p, v, a)).y[:, -1]
    x_ee[-1] = arm.ee(y[:2], y[2:4])[0][:2]
    return x_ee


def gauss_seidel_exchange(s: Setup, steps: int):
    """One macro step k, t_k -> t_{k+1}, in EX2's order target, arm, ctrl, human."""
    arm, ctrl, target = s.arm, s.ctrl, s.target
    decay = np.exp(-s.Ka * H)
    y = arm.initial_state()
    tau = ctrl.law(*s.ctrl_inputs(y, target[0]))["tau"]  # after initialization
    u_cmd = np.zeros(2)  # the muscle starts relaxed
    x_ee = np.empty((steps + 1, 2))
    x_ee[0] = arm.ee(y[:2], y[2:4])[0][:2]
    for k in range(steps):
        u = s.strength * u_cmd  # human's output at t_k
        y = solve_ivp(lambda t, z: arm.rhs(z, tau, u), (k * H, (k + 1) * H), y, method="DOP853", rtol=1e-10,
                      atol=1e-12).y[:, -1]
        x_ee[k + 1] = arm.ee(y[:2], y[2:4])[0][:2]
        inputs = s.ctrl_inputs(y, target[k + 1])  # the controller reads the arm and target at t_{k+1}
        ctrl.step(inputs, H)
        tau = ctrl.law(*inputs)["tau"]
        # the human records the target it is given (at t_{k+1}) and sees the one recorded a
        # delay earlier; before the start it has been seeing the initial target
        p, v, a = s.perceived(target[k + 1 - s.delay] if k >= s.delay else target[0])
        goal = s.m * (-s.Kp * (y[4:6] - p) - s.Kv * (y[6:8] - v) + s.Ka * a) / s.Ka
        u_cmd = goal + (u_cmd - goal) * decay
    return x_ee


def test_ex2_cosimulation_matches_the_monolithic_solve(ex2):
    sc, result = ex2
    x_mono = continuous_human(Setup(result), int(round(SECONDS / H)))
    x_cosim = result.trace["arm_a.x"]
    deviation = np.max(np.linalg.norm(x_cosim - x_mono, axis=1))
    print(f"EX2 co-simulation vs monolithic: max end-effector deviation {deviation:.3e} m over {SECONDS} s")
    assert deviation <= TOLERANCE
    # and the comparison can fail: the co-simulation is far from a run without the human
    assert np.max(np.abs(x_cosim - x_cosim[0])) > 100 * deviation


def test_the_masters_exchange_is_exactly_gauss_seidel(ex2):
    sc, result = ex2
    steps = int(round(EXCHANGE_SECONDS / H))
    x_ref = gauss_seidel_exchange(Setup(result), steps)
    x_cosim = result.trace["arm_a.x"][:steps + 1]
    deviation = np.max(np.linalg.norm(x_cosim - x_ref, axis=1))
    print(f"EX2 against its Gauss-Seidel exchange: max end-effector deviation {deviation:.3e} m over "
          f"{EXCHANGE_SECONDS} s")
    assert deviation <= EXCHANGE_TOLERANCE
    assert np.max(np.abs(x_cosim - x_cosim[0])) > 1e6 * deviation
