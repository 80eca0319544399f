"""The same FMU under fmpy and under libcosim (an independent FMI runner, in C++)
gives identical outputs."""
import numpy as np
import pytest
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave
from fmpy import read_model_description

from conftest import ALL_FMUS, fmu_path
from orchestrator.fmu_backend import FmuComponent

STEPS = 2000
STEP = 1e-3
INPUTS = {"tau[1]": 0.6, "tau[2]": -0.3, "u[1]": 2.0, "u[2]": -1.5}
OUTPUTS = ["q[1]", "q[2]", "qd[1]", "x[1]", "x_hand[2]", "f_sensor[1]", "xdd[2]", "tau_applied[1]"]


def run_fmpy(name):
    fmu = FmuComponent(fmu_path(name), "arm")
    fmu.set_parameters(INPUTS)
    fmu.initialize(0.0)
    out = fmu.resolve(OUTPUTS)
    rows = []
    for k in range(STEPS):
        fmu.step(k * STEP, STEP)
        rows.append(fmu.get_outputs(out))
    fmu.terminate()
    return np.array(rows)


def run_libcosim(name):
    md = read_model_description(str(fmu_path(name)))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    execution = CosimExecution.from_step_size(step_size=int(STEP * 1e9))
    slave = CosimLocalSlave(fmu_path=str(fmu_path(name)), instance_name="arm")
    index = execution.add_local_slave(local_slave=slave)
    for port, value in INPUTS.items():
        assert execution.real_initial_value(index, vr[port], value)
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer=observer)
    rows = []
    for _ in range(STEPS):
        assert execution.step()
        rows.append(observer.last_real_values(index, [vr[p] for p in OUTPUTS]))
    return np.array(rows)


@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_and_libcosim_agree_exactly(name):
    ours, theirs = run_fmpy(name), run_libcosim(name)
    assert np.ptp(ours[:, 0]) > 1e-3  # the arm really moved
    np.testing.assert_array_equal(theirs, ours)
