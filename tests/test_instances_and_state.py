"""Arm instances are independent; FMU states and their serialized form continue a run
bit for bit; fmi2Reset restores the start values; the sensor noise is seeded."""
import numpy as np
import pytest

from conftest import ARM_FMUS, fmu_path
from orchestrator.cosim import FmuComponent

STEP = 1e-3


def ports(fmu, prefix, count):
    return [f"{prefix}[{i + 1}]" for i in range(count)]


def dims(fmu):
    names = fmu.ports()
    n = sum(1 for k in names if k.startswith("tau["))
    m = sum(1 for k in names if k.startswith("u["))
    return n, m


def drive(fmu, t0, steps):
    """Step with a deterministic input and return the recorded outputs."""
    n, m = dims(fmu)
    tau_h, u_h = fmu.resolve(ports(fmu, "tau", n)), fmu.resolve(ports(fmu, "u", m))
    out_h = fmu.resolve(ports(fmu, "q", n) + ports(fmu, "qd", n) + ports(fmu, "x_hand", m) + ports(fmu, "f_sensor", m))
    rows = []
    for k in range(steps):
        t = t0 + k * STEP
        fmu.set_inputs(tau_h, 0.5 * np.sin(3 * t + np.arange(n)))
        fmu.set_inputs(u_h, 2.0 * np.cos(2 * t + np.arange(m)))
        fmu.step(t, STEP)
        rows.append(fmu.get_outputs(out_h))
    return np.array(rows)


def make(name, params=None):
    fmu = FmuComponent(fmu_path(name), "arm")
    fmu.set_parameters({"sensor_noise": 0.5, **(params or {})})
    fmu.initialize(0.0)
    return fmu


@pytest.mark.parametrize("name", ARM_FMUS)
def test_two_instances_in_one_process_stay_independent(name):
    solo_a, solo_b = make(name), make(name, {"hand_mass": 0.8, "sensor_seed": 9})
    ref_a, ref_b = drive(solo_a, 0.0, 300), drive(solo_b, 0.0, 300)
    solo_a.terminate(), solo_b.terminate()
    a, b = make(name), make(name, {"hand_mass": 0.8, "sensor_seed": 9})
    got_a, got_b = [], []
    for k in range(300):  # interleaved, one step each
        got_a.append(drive(a, k * STEP, 1)[0])
        got_b.append(drive(b, k * STEP, 1)[0])
    np.testing.assert_array_equal(np.array(got_a), ref_a)
    np.testing.assert_array_equal(np.array(got_b), ref_b)
    assert not np.array_equal(ref_a, ref_b)


@pytest.mark.parametrize("name", ARM_FMUS)
def test_state_round_trip_continues_bit_for_bit(name):
    fmu = make(name)
    drive(fmu, 0.0, 200)
    state = fmu.get_state()
    first = drive(fmu, 0.2, 300)
    fmu.set_state(state)
    again = drive(fmu, 0.2, 300)
    np.testing.assert_array_equal(again, first)

    blob = fmu.serialize_state(state)
    fmu.free_state(state)
    other = make(name)  # a fresh instance continues from the serialized state
    restored = other.deserialize_state(blob)
    other.set_state(restored)
    np.testing.assert_array_equal(drive(other, 0.2, 300), first)
    fmu.terminate(), other.terminate()


@pytest.mark.parametrize("name", ARM_FMUS)
def test_reset_restores_start_values(name):
    fresh = make(name)
    expected = drive(fresh, 0.0, 100)
    fresh.terminate()
    fmu = FmuComponent(fmu_path(name), "arm")
    fmu.set_parameters({"hand_mass": 3.0, "sensor_noise": 0.5})
    fmu.initialize(0.0)
    drive(fmu, 0.0, 50)
    fmu.reset()  # back to the table's start values, hand_mass included
    fmu.set_parameters({"sensor_noise": 0.5})
    fmu.initialize(0.0)
    np.testing.assert_array_equal(drive(fmu, 0.0, 100), expected)
    fmu.terminate()


@pytest.mark.parametrize("name", ARM_FMUS)
def test_sensor_noise_is_seeded_per_instance(name):
    runs = {}
    for seed in (1, 1, 2):
        fmu = make(name, {"sensor_seed": seed})
        runs.setdefault(seed, []).append(drive(fmu, 0.0, 200))
        fmu.terminate()
    np.testing.assert_array_equal(runs[1][0], runs[1][1])
    assert not np.array_equal(runs[1][0], runs[2][0])
