"""Hardening, the FMUs' part (issue 18): a restored FMU state is checked field by field,
the work of one call is bounded, and fmi2OK comes only with finite outputs.

Two layers. The misuse driver (tests/c/fmi_misuse.c, ASan and UBSan) holds the C
regression tests of every example of the issue and is run here with the hardening
parameter sets; this file checks that each of those tests ran and passed. The rest goes
through the FMU binaries as a master sees them (fmpy, FmuComponent)."""
import ctypes
import math
import os
import re
import struct
import subprocess

import numpy as np
import pytest
from fmpy import read_model_description

from conftest import ALL_FMUS, BUILD, FOLDER, ROOT, fmu_path, fmugen
from orchestrator.cosim import FmuComponent
from orchestrator.cosim.errors import ComponentError

# The glue's serialized state (fmus/common/fmu_glue.c): a 56-byte header (magic, version,
# size, GUID), then InstanceCore: state (4 bytes and 4 of padding), t_start, ticks, offset,
# h_internal (8 bytes each), outputs_dirty, ...
HEADER = 56
STATE, T_START, TICKS, OFFSET, H_INTERNAL, OUTPUTS_DIRTY = (HEADER + k for k in (0, 8, 16, 24, 32, 40))
MAX_SUBSTEPS = 1_000_000
MIN_INTERNAL_STEP = 1e-6


def internal_step(fmu):
    table = ROOT / "fmus" / FOLDER[fmu] / "variables.toml"
    return fmugen.load_model(table, fmu).internal_step


def bad_tables(folder):
    """Tables that must be refused quickly: not regular files, too big, too many lines."""
    fifo = folder / "fifo.csv"
    os.mkfifo(fifo)
    big = folder / "big.csv"
    big.write_bytes(b"# padding\n" * 210_000)  # 2.1 MB
    blanks = folder / "blanks.csv"
    blanks.write_bytes(b"\n" * 20_000 + b"0,0.1,0.4\n1,0.1,0.4\n")
    nul_lines = folder / "nul_lines.csv"
    nul_lines.write_bytes(b"\0\n" * 20_000)
    long_line = folder / "long_line.csv"
    long_line.write_text("0," + "1" * 600 + ",0.4\n1,0.1,0.4\n")
    rows = folder / "rows.csv"
    rows.write_text("".join(f"{k},0.1,0.4\n" for k in range(1025)))
    return [f"kind=2,table_file=/dev/zero@/dev/zero is not a regular file",
            f"kind=2,table_file={fifo}@is not a regular file",
            f"kind=2,table_file={folder}@is not a regular file",
            f"kind=2,table_file={big}@a table has at most 1048576",
            f"kind=2,table_file={blanks}@too many lines",
            f"kind=2,table_file={nul_lines}@too many lines",
            f"kind=2,table_file={long_line}@longer than 511 bytes",
            f"kind=2,table_file={rows}@too many rows"]


def hardening_cases(fmu, folder):
    step = internal_step(fmu)
    cases = [f"{step}=1e-12@at least 1e-06", f"{step}=5e-7@at least 1e-06"]
    if fmu == "blf_controller":
        cases.append("K_i=1e-200@K_i")  # the barrier's square underflowed: V1 = NaN
    if fmu == "target":
        cases += bad_tables(folder)
    return cases


# Lines the driver must print "ok" for: the C regression test of each example (by FMU
# folder, or by variant where the variants of a folder differ in their state).
EXPECTED = {
    None: ["deserializing a state with machine state 0 is refused, naming state",
           "deserializing a state with 'instantiated' after three steps is refused, naming state",
           "setting a state with 'initialization mode' after three steps is refused, naming state",
           "deserializing a state with h_internal = nan is refused, naming h_internal",
           "deserializing a state with ticks = 2^63 is refused, naming ticks",
           "the restored instance continues bit for bit",
           "a step of 1e+07 s is refused",
           "a step of FMU_MAX_SUBSTEPS + 10 internal steps is refused",
           "a start time at which the clock cannot tick is refused",
           "a step that does not advance the time in double precision is refused",
           "a step past 2^53 internal steps is refused",
           "solver_step = 1e-12 is refused at initialization, naming it and the limit",
           "bad parameter solver_step=1e-12@at least 1e-06 is refused",
           # issue 24, item 8: every bounded parameter, both sides of each bound
           "the bounded parameters take the values of their bounds",
           "the bounded parameters refuse the next value beyond each bound, naming it, and keep the value they had",
           # issue 24, item 8: a state taken while instantiated, relabelled as initialized
           *(f"{check} a state taken while instantiated and relabelled '{label}'{tail}"
             for label in ("step complete", "step failed", "terminated")
             for check, tail in (("deserializing a state with", " is refused"),
                                 ("setting a state with", " is refused"),
                                 ("after the refused state with", " the instance keeps its core"),
                                 ("after the refused state with", " the run goes on bit for bit")))],
    "target": ["deserializing a state with components = 17 in initialization mode is refused",
               "deserializing a state with components = 2^30 in initialization mode is refused",
               "deserializing a state with rows = 0 in a table is refused, naming rows",
               "setting a state with rows = 5000 is refused, naming rows",
               "deserializing a state with a spline unlike the table's rows is refused, naming restored state: second",
               "deserializing a state with table rows in a multi-sine is refused, naming restored state: rows",
               "deserializing a state with a forged initialized state (no sines) is refused, naming restored state: freq",
               "deserializing a state with a phase unlike the seed's is refused, naming restored state: phase",
               "target from t = -5 with fade_in = 0: OK and finite",
               "bad parameter kind=2,table_file=/dev/zero@/dev/zero is not a regular file is refused"],
    "human_hand": ["human_hand from t = 1e307: refused at initialization, naming the start time",
                   "human_hand from t = 1e12 without tremor: OK and u finite",
                   "deserializing a state with next = 2^63 is refused, naming next",
                   "deserializing a state with decay unlike exp(-K_a solver_step) is refused, naming restored state: decay",
                   "deserializing a state with a tremor phase unlike the seed's is refused, naming restored state: tremor",
                   "deserializing a state with a forged initialized state with a live generator is refused, naming "
                   "restored state: delay_samples",
                   "input x_hand[2] = 1e+308: the FMU takes its own state back after the step"],
    "blf_controller": ["blf_controller with x_ref[1] = 1e300: the step is discarded",
                       "bad parameter K_i=1e-200@K_i is refused, naming K_i",
                       "deserializing a state with k_d = 0 is refused, naming k_d",
                       "deserializing a state with a forged initialized state is refused, naming restored state: k_d"],
    "blf_dual": ["deserializing a state with a safe-mode reason that is none is refused, naming safe",
                 "deserializing a state with the law's epsilon unlike the parameter's is refused, naming restored "
                 "state: p.eps",
                 "deserializing a state with a forged initialized state is refused, naming restored state: p.K1",
                 "blf_dual with x_ref[1] = 1e300: the law stops in its safe mode, outputs finite"],
    "exo_arm": ["deserializing a state with a chain mass unlike the link's is refused, naming chain",
                "deserializing a state with a forged initialized state with a live generator is refused, naming "
                "restored state: chain."],
    "exo_arm5": ["deserializing a state with a chain mass unlike the link's is refused, naming chain",
                 "deserializing a state with a forged initialized state with a live generator is refused, naming "
                 "restored state: chain."],
    "exo_dual": ["deserializing a state with a left chain mass unlike the link's is refused, naming arms",
                 "deserializing a state with a board frame unlike the parameters is refused, naming arms",
                 "deserializing a state with a forged initialized state with a live generator is refused, naming "
                 "restored state: arms.left."],
    "intention_estimator": ["deserializing a state with K^ = 0 in adaptive_impedance is refused, naming K",
                            "deserializing a state with B^ unlike B_e in goal integration is refused, naming "
                            "restored state: B (",
                            "deserializing a state with Xi^ other than 0 in goal integration is refused, naming "
                            "restored state: Xi (",
                            "deserializing a state with a forged initialized state is refused, naming restored state: K ("],
}


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_hardening_regressions_under_sanitizers(fmu, tmp_path):
    binary = BUILD / "ctest" / f"{fmu}_misuse"
    if not binary.exists():
        pytest.fail(f"{binary} is missing: run `make ctests`")
    cases = hardening_cases(fmu, tmp_path)
    # a FIFO or /dev/zero that were read would block or never end: the timeout says so
    proc = subprocess.run([str(binary), *cases], capture_output=True, text=True, timeout=120)
    out = proc.stdout + proc.stderr
    assert "Sanitizer" not in out and "runtime error" not in out, out[-4000:]
    failures = [line for line in proc.stdout.splitlines() if line.startswith("not ok")]
    assert proc.returncode == 0 and not failures, "\n".join(failures) + "\n" + out[-4000:]
    oks = [line[len("ok - "):] for line in proc.stdout.splitlines() if line.startswith("ok - ")]
    own = EXPECTED.get(fmu, []) if FOLDER[fmu] in ("exo_arm", "blf_controller") else EXPECTED.get(FOLDER[fmu], [])
    for expected in EXPECTED[None] + own:
        expected = expected.replace("solver_step", internal_step(fmu))
        assert any(line.startswith(expected) for line in oks), f"no passing check {expected!r}"


# ----------------------------------------------------------------------------- as a master sees it
def running(fmu, steps=3, start=0.0, **params):
    c = FmuComponent(fmu_path(fmu), fmu)
    c.set_parameters(params)
    c.initialize(start)
    for k in range(steps):
        c.step(start + k * 1e-3, 1e-3)
    return c


def outputs(c):
    names = [n for n, p in c.ports().items() if p.causality == "output" and p.type == "Real"]
    return c.get_outputs(c.resolve(names))


def patched(blob, offset, fmt, value):
    data = bytearray(blob)
    struct.pack_into(fmt, data, offset, value)
    return bytes(data)


@pytest.mark.parametrize("fmu", ALL_FMUS)
@pytest.mark.parametrize("field, offset, fmt, value", [
    ("state", STATE, "<I", 1 << 6),              # fatal: never a state one can take
    ("state", STATE, "<I", 1),                   # 'instantiated' after three steps
    ("h_internal", H_INTERNAL, "<d", math.nan),  # made doStep loop 2^63 times
    ("h_internal", H_INTERNAL, "<d", 1e-12),
    ("ticks", TICKS, "<Q", 1 << 63),
    ("offset", OFFSET, "<d", math.inf),
    ("offset", OFFSET, "<d", -math.inf),         # both sides: a check on one side only passed with +inf
    ("t_start", T_START, "<d", math.nan),
    ("outputs_dirty", OUTPUTS_DIRTY, "<i", 7),
    ("outputs_dirty", OUTPUTS_DIRTY, "<i", -1),
])
def test_a_tampered_serialized_state_is_refused_naming_the_field(fmu, field, offset, fmt, value):
    c = running(fmu)
    state = c.get_state()
    blob = c.serialize_state(state)
    c.free_state(state)
    c.free_state(c.deserialize_state(blob))  # the untampered bytes are taken back
    with pytest.raises(ComponentError, match=rf"fmi2DeSerializeFMUstate: restored state: {field} .*refused"):
        c.deserialize_state(patched(blob, offset, fmt, value))
    c.terminate()


GUID = 16  # the header's GUID: after magic, version (4 bytes each) and size (8)


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_a_state_with_another_guid_is_refused(fmu):
    """A state of the same size whose GUID differs (another build of the FMU, another
    variant of the same layout) is refused both as bytes and as a state in memory."""
    c = running(fmu)
    state = c.get_state()
    blob = c.serialize_state(state)
    c.free_state(state)
    first = blob[GUID + 1:GUID + 2]  # the first hex digit after the brace
    other = patched(blob, GUID + 1, "<c", b"0" if first != b"0" else b"1")
    with pytest.raises(ComponentError, match="fmi2DeSerializeFMUstate: the bytes are not a state of this FMU"):
        c.deserialize_state(other)
    target = c.deserialize_state(blob)
    ctypes.memmove(target, other, len(other))
    with pytest.raises(ComponentError, match="fmi2SetFMUstate: the FMU state was not made by this FMU"):
        c.set_state(target)
    c.terminate()


def real_parameter_in_state(fmu, blob):
    """A bounded Real parameter whose start value occurs exactly once in the serialized
    state (so its bytes are the parameter's), with its byte offset and bounds."""
    md = read_model_description(str(fmu_path(fmu)))
    for v in md.modelVariables:
        if v.causality != "parameter" or v.type != "Real" or v.min is None or v.max is None:
            continue
        pattern = struct.pack("<d", float(v.start))
        if blob.count(pattern) == 1 and float(v.min) < float(v.start) < float(v.max):
            return v.name, blob.index(pattern), float(v.min), float(v.max)
    raise AssertionError(f"{fmu}: no bounded Real parameter has a start value found once in the state")


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_a_restored_parameter_beyond_either_bound_is_refused_naming_it(fmu):
    """Each side of a parameter's bounds in a restored state, as the setter checks them
    (test_model_description.py): the next double below the minimum and above the maximum."""
    c = running(fmu)
    state = c.get_state()
    blob = c.serialize_state(state)
    c.free_state(state)
    name, at, lo, hi = real_parameter_in_state(fmu, blob)
    for value in (np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)):
        with pytest.raises(ComponentError, match=rf"restored state: {re.escape(name)} = .* is outside its bounds"):
            c.deserialize_state(patched(blob, at, "<d", value))
    c.free_state(c.deserialize_state(blob))  # the untampered bytes are taken back
    c.terminate()


@pytest.mark.parametrize("fmu", ALL_FMUS)
@pytest.mark.parametrize("offset", [1e-4, -1e-4])
def test_a_state_before_initialization_with_an_offset_is_refused(fmu, offset):
    """A state taken while instantiated has no time past its start: neither steps (the
    misuse driver's ticks case) nor an offset off the grid point."""
    pre = FmuComponent(fmu_path(fmu), "pre")
    state = pre.get_state()
    blob = pre.serialize_state(state)
    pre.free_state(state)
    with pytest.raises(ComponentError, match=r"restored state: state = 'instantiated'.*time has passed"):
        pre.deserialize_state(patched(blob, OFFSET, "<d", offset))
    pre.terminate()


def internal_step_start(fmu):
    table = ROOT / "fmus" / FOLDER[fmu] / "variables.toml"
    model = fmugen.load_model(table, fmu)
    return next(v.start[0] for v in model.variables if v.name == model.internal_step)


def forged_initialized(fmu, label):
    """A state taken while instantiated, relabelled as initialized (issue 24, item 8): the
    machine state `label` and the internal step, without which h_internal = 0 refuses it."""
    pre = FmuComponent(fmu_path(fmu), "pre")
    state = pre.get_state()
    blob = pre.serialize_state(state)
    pre.free_state(state)
    pre.terminate()
    return patched(patched(blob, STATE, "<I", label), H_INTERNAL, "<d", internal_step_start(fmu))


def without_machine_state(blob):
    return blob[:STATE] + blob[STATE + 4:]


@pytest.mark.parametrize("fmu", ALL_FMUS)
@pytest.mark.parametrize("label", [4, 8, 16], ids=["step_complete", "step_failed", "terminated"])
@pytest.mark.parametrize("restore", ["deserialize", "set_state"])
def test_a_state_taken_before_initialization_and_relabelled_initialized_is_refused(fmu, label, restore):
    """target, intention_estimator and blf_dual took it, and target stepped without
    model_initialize ever having run; every model now checks, on restore, the state its
    initialization derives from the parameters. The instance keeps its core (its machine
    state goes to error, as FMI 2.0 says of fmi2Error), and the state taken before it goes
    on bit for bit."""
    forged = forged_initialized(fmu, label)
    c, twin = running(fmu), running(fmu)
    good = c.get_state()
    before, expected = c.serialize_state(good), outputs(c)
    with pytest.raises(ComponentError, match=r"restored state: .* the state is refused"):
        if restore == "deserialize":
            c.deserialize_state(forged)
        else:
            target = c.deserialize_state(before)  # an FMU state in memory holding the forged bytes
            ctypes.memmove(target, forged, len(forged))
            c.set_state(target)
    np.testing.assert_array_equal(outputs(c), expected)
    after = c.get_state()
    assert without_machine_state(c.serialize_state(after)) == without_machine_state(before)
    c.set_state(good)
    c.step(3e-3, 1e-3)
    twin.step(3e-3, 1e-3)
    np.testing.assert_array_equal(outputs(c), outputs(twin))
    c.terminate(), twin.terminate()


def test_a_state_refused_on_one_instance_is_taken_by_another_unchanged():
    c = running("target", 5)
    state = c.get_state()
    blob = c.serialize_state(state)
    expected = outputs(c)
    other = FmuComponent(fmu_path("target"), "other")  # instantiated: not yet initialized
    other.set_state(other.deserialize_state(blob))
    np.testing.assert_array_equal(outputs(other), expected)
    other.step(5e-3, 1e-3)
    c.step(5e-3, 1e-3)
    np.testing.assert_array_equal(outputs(other), outputs(c))
    c.terminate(), other.terminate()


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_one_step_takes_at_most_a_million_internal_steps(fmu):
    c = running(fmu, 1)
    with pytest.raises(ComponentError, match=r"one fmi2DoStep takes at most 1000000 \(split the step\)"):
        c.step(1e-3, 1e7)
    c.terminate()
    c = FmuComponent(fmu_path(fmu), fmu)
    c.set_parameters({internal_step(fmu): 1e-12})
    with pytest.raises(ComponentError, match=rf"{internal_step(fmu)}: the internal step must be at least 1e-06 s"):
        c.initialize(0.0)
    c.terminate()


def test_target_reads_no_fifo_and_no_device(tmp_path):
    fifo = tmp_path / "table.csv"
    os.mkfifo(fifo)
    for path in (fifo, "/dev/zero"):
        c = FmuComponent(fmu_path("target"), "target")
        c.set_parameters({"kind": 2, "table_file": str(path)})
        with pytest.raises(ComponentError, match="is not a regular file"):
            c.initialize(0.0)
        c.terminate()


@pytest.mark.parametrize("start", [-1.0, -3.5, -1e6])
def test_target_before_zero_without_fade_in_is_finite(start):
    for params in ({}, {"kind": 1}, {"fade_in": 2.0}):
        c = running("target", 20, start, **params)
        assert np.all(np.isfinite(outputs(c)))
        c.terminate()


def test_target_before_zero_with_fade_in_rests_at_the_centre():
    c = running("target", 3, -2.0, fade_in=2.0)
    np.testing.assert_array_equal(c.get(["t[1]", "t[2]", "td[1]", "td[2]", "tdd[1]", "tdd[2]"]),
                                  [0.15, 0.4, 0.0, 0.0, 0.0, 0.0])
    c.terminate()


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_a_start_time_at_which_the_clock_cannot_tick_is_refused(fmu):
    # human_hand from t = 1e307 gave u = NaN (sin of an infinite tremor phase) with fmi2OK;
    # the fuzzer found a step of 1000 s at t = -1e300 that returned fmi2OK and moved nothing
    for start in (1e307, -1e300):
        c = FmuComponent(fmu_path(fmu), fmu)
        with pytest.raises(ComponentError, match=r"the start time \S+ is too large for internal steps"):
            c.initialize(start)
        c.terminate()


def test_human_hand_far_in_time_without_tremor_is_finite():
    c = running("human_hand", 5, 1e5)
    assert np.all(np.isfinite(outputs(c)))
    c.terminate()


def test_blf_controller_tiny_K_i_is_refused():
    c = FmuComponent(fmu_path("blf_controller"), "blf")
    c.set_parameters({"K_i": 1e-200})
    with pytest.raises(ComponentError, match=r"K_i: gives a barrier k_d .* whose square underflows"):
        c.initialize(0.0)
    c.terminate()


@pytest.mark.parametrize("fmu, params, port, value", [
    ("blf_controller", {}, "x_ref[1]", 1e300),                # P = K_i f^N overflows
    ("blf_controller", {}, "x_ref[2]", 1e300),
    ("intention_estimator", {"mode": 1}, "xd[1]", 1e300),     # td_hat: inf - inf
    # human_hand discards the step itself (its motor command, u's source), in the glue's words (issue 18)
    ("human_hand", {}, "x_hand[2]", 1e308),
])
def test_a_huge_input_is_discarded_naming_the_output(fmu, params, port, value):
    c = running(fmu, 2, **params)
    before = outputs(c)
    c.set_inputs(c.resolve([port]), [value])
    with pytest.raises(ComponentError, match=r"Discard .*output \S+ = -?(inf|nan) at t = .* is not finite .*"
                                             r"largest input: " + re.escape(port) + r" = 1e\+30[08]"):
        c.step(2e-3, 1e-3)
    np.testing.assert_array_equal(outputs(c), before)  # the outputs keep their last finite values
    c.terminate()
