"""The same FMU under fmpy and under libcosim (an independent FMI runner, in C++)
gives identical outputs."""
import numpy as np
import pytest
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from fmpy import read_model_description

from conftest import ALL_FMUS, blf_dual_point, fmu_path
from orchestrator.cosim import FmuComponent

STEPS = 2000
STEP = 1e-3
ARM = ({"tau[1]": 0.6, "tau[2]": -0.3, "u[1]": 2.0, "u[2]": -1.5, "sensor_noise": 0.2},
       ["q[1]", "q[2]", "qd[1]", "x[1]", "x_hand[2]", "f_sensor[1]", "xdd[2]", "tau_applied[1]"])
# per FMU: constant inputs and noise settings that make it move, and the outputs compared
CASES = {
    "exo_arm": ARM,
    "exo_arm5": ARM,
    # both arms, both hands, the board's sensor and the contact (the pen starts on the board)
    "exo_dual": ({"tau[1]": 0.6, "tau[4]": -0.3, "u[1]": 2.0, "u[5]": -1.5, "sensor_noise": 0.2},
                 ["q[1]", "q[4]", "qd[2]", "x[4]", "x_hand[2]", "f_sensor[1]", "xdd[5]", "tau_applied[1]",
                  "lambda_n", "x_co[2]", "board_force[3]", "board_torque[1]"]),
    "human_hand": ({"t[1]": 0.1, "td[2]": 0.05, "x_hand[2]": -0.02, "motor_noise": 0.1, "visual_noise": 0.001,
                    "tremor_amplitude": 0.5},
                   ["u[1]", "u[2]", "t_perceived[1]", "td_perceived[2]", "intention[1]"]),
    # the table comes from resources/, found through fmuResourceLocation in both runners
    "target": ({"kind": 2}, ["t[1]", "t[2]", "td[1]", "tdd[2]"]),
    "intention_estimator": ({"mode": 1, "f_sensor[1]": 2.0, "xd[2]": 0.1, "x[1]": 0.2, "gamma_K": 5.0},
                            ["t_hat[1]", "td_hat[2]", "tdd_hat[1]", "K_hat[1]", "B_hat[2]", "Xi_hat[1]", "f_hat[1]"]),
    # a still arm 5 cm from its reference: robot region, adaptation running
    "blf_controller": ({"q[1]": 0.5, "q[2]": 1.2, "qd[1]": 0.2, "x_ref[1]": 0.3, "x_ref[2]": 0.4, "xd_ref[2]": 0.02,
                        "gamma": 0.01},
                       ["tau[1]", "tau[2]", "P", "V1", "region", "theta_hat[1]", "theta_hat[4]", "barrier_margin"]),
    # the bimanual law at a generic state, its adaptation running fast (c_hat_3 moves first)
    "blf_dual": ({**blf_dual_point(12), "Gamma[3]": 50.0}, ["c_hat[3]", "tau[1]", "tau[3]", "tau[5]", "e2[1]", "tau_f", "c_hat[2]", "barrier_margin"]),
}


def run_fmpy(name):
    inputs, outputs = CASES[name]
    fmu = FmuComponent(fmu_path(name), "arm")
    fmu.set_parameters(inputs)
    fmu.initialize(0.0)
    out = fmu.resolve(outputs)
    rows = []
    for k in range(STEPS):
        fmu.step(k * STEP, STEP)
        rows.append(fmu.get_outputs(out))
    fmu.terminate()
    return np.array(rows)


def run_libcosim(name):
    inputs, outputs = CASES[name]
    md = read_model_description(str(fmu_path(name)))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    execution = CosimExecution.from_step_size(step_size=int(STEP * 1e9))
    slave = CosimLocalSlave(fmu_path=str(fmu_path(name)), instance_name="arm")
    index = execution.add_local_slave(local_slave=slave)
    types = {v.name: v.type for v in md.modelVariables}
    for port, value in inputs.items():
        assert (execution.real_initial_value(index, vr[port], value) if types[port] == "Real"
                else execution.integer_initial_value(index, vr[port], int(value)))
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    rows = []
    for _ in range(STEPS):
        assert execution.step()
        rows.append(observer.last_real_values(index, [vr[p] for p in outputs]))
    return np.array(rows)


@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_and_libcosim_agree_exactly(name):
    ours, theirs = run_fmpy(name), run_libcosim(name)
    assert np.ptp(ours[:, 0]) > 1e-3  # the arm really moved
    np.testing.assert_array_equal(theirs, ours)
