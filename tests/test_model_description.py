"""Each .fmu ships what its variable table generates, validates cleanly, documents
its ports, and rebuilds from its own sources/ with `fmpy compile`."""
import os
import re
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from conftest import ALL_FMUS, FOLDER, ROOT, blf_dual_point, fmu_path, fmugen
from orchestrator.cosim.errors import ComponentError
from orchestrator.cosim.fmu import FmuComponent

# per FMU: start values that make it move, and outputs to compare
RUN = {
    "exo_arm": ({"tau[1]": 0.8, "u[1]": 3.0}, ["q[1]", "q[2]", "x_hand[1]"]),
    "exo_arm5": ({"tau[1]": 0.8, "u[1]": 3.0}, ["q[1]", "q[2]", "x_hand[1]"]),
    "exo_dual": ({"tau[1]": 0.8, "u[1]": 3.0}, ["q[1]", "q[4]", "x_hand[1]", "x_co[3]", "board_force[3]"]),
    "human_hand": ({"t[1]": 0.1, "td[2]": 0.05, "motor_noise": 0.1}, ["u[1]", "u[2]", "intention[1]"]),
    "target": ({"kind": 2}, ["t[1]", "td[2]", "tdd[1]"]),
    "intention_estimator": ({"mode": 1, "f_sensor[1]": 2.0, "xd[2]": 0.1, "x[1]": 0.2}, ["t_hat[1]", "K_hat[1]", "f_hat[2]"]),
    "blf_dual": (blf_dual_point(12), ["tau[2]", "tau[3]", "e2[1]", "c_hat[3]"]),
    "blf_controller": ({"q[2]": 1.2, "qd[1]": 0.3, "x_ref[1]": 0.1, "x_ref[2]": 0.5, "xd_ref[1]": 0.05},
                       ["tau[1]", "tau[2]", "V1", "theta_hat[1]"]),
}


def table_model(name):
    return fmugen.load_model(ROOT / "fmus" / FOLDER[name] / "variables.toml", name)


@pytest.mark.parametrize("name", ALL_FMUS)
def test_shipped_files_match_the_variable_table(name):
    model = table_model(name)
    with zipfile.ZipFile(fmu_path(name)) as zf:
        assert zf.read("modelDescription.xml").decode() == fmugen.render_model_description(model)
        assert zf.read("sources/model_vars.h").decode() == fmugen.render_header(model)
        names = set(zf.namelist())
    assert f"binaries/linux64/{name}.so" in names
    for src in fmugen.source_files(model):
        assert f"sources/{src.name}" in names


@pytest.mark.parametrize("name", ALL_FMUS)
def test_model_description_lists_every_table_variable(name):
    model = table_model(name)
    md = read_model_description(str(fmu_path(name)))
    shipped = {v.name: v for v in md.modelVariables}
    for vr, var, k, sname in model.scalars():
        assert shipped[sname].valueReference == vr
        assert shipped[sname].causality == var.causality
        if var.start:  # fmpy keeps the XML text of start values
            assert str(shipped[sname].start) == fmugen._xml_number(var.start[k], var.type)
    assert len(shipped) == sum(v.count for v in model.variables)


@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_validation_finds_no_problems(name):
    assert validate_fmu(str(fmu_path(name))) == []


@pytest.mark.parametrize("name", ALL_FMUS)
def test_documentation_names_every_variable_and_the_equations(name):
    with zipfile.ZipFile(fmu_path(name)) as zf:
        doc = zf.read("documentation/index.html").decode()
    for var in table_model(name).variables:
        assert var.scalar_names()[0] in doc, var.name
        if var.unit:
            assert var.unit in doc
    needle = {"human_hand": ["eq. (1)"], "target": ["multi-sine", "spline"],
              "intention_estimator": ["eq. (8)", "(12)", "Sign convention"],
              "blf_controller": ["eq. (28)", "k_d", "regressor"],
              "blf_dual": ["(23)", "(33)", "Safe mode", "Sign convention"]}.get(name, ["eq. (3)", "Sign convention"])
    assert all(n in doc for n in needle)


# Parameters that need no bound: every integer is a seed of the noise generators.
UNBOUNDED_PARAMETERS = {"seed", "sensor_seed"}


def bounded_parameters(name):
    """(FMI name, type, min, max) of every Real and Integer parameter with bounds, from
    the shipped modelDescription.xml."""
    md = read_model_description(str(fmu_path(name)))
    return [(v.name, v.type, float(v.min), float(v.max)) for v in md.modelVariables
            if v.causality == "parameter" and v.type in ("Real", "Integer") and v.min is not None and v.max is not None]


@pytest.mark.parametrize("name", ALL_FMUS)
def test_every_parameter_has_both_bounds(name):
    """Every Real or Integer parameter feeds an output, and an unbounded one let the fuzzer
    drive f_sensor to 4e175 (exo_arm's sensor_bias, issue 24): each has a min and a max
    (the variable tables say why), but the seeds."""
    md = read_model_description(str(fmu_path(name)))
    missing = [v.name for v in md.modelVariables if v.causality == "parameter" and v.type in ("Real", "Integer")
               and (v.min is None or v.max is None) and v.name not in UNBOUNDED_PARAMETERS]
    assert missing == []
    assert all(float(v.min) <= float(v.start) <= float(v.max) for v in md.modelVariables
               if v.causality == "parameter" and v.min is not None and v.max is not None)


@pytest.mark.parametrize("name", ALL_FMUS)
def test_parameter_bounds_are_enforced_on_set(name):
    """Each bound of each parameter, from the model description: the bound itself is taken,
    the next value beyond it (the next double, or the next integer) is refused by the
    setter with fmi2Error, naming the parameter and its bounds."""
    fmu = FmuComponent(fmu_path(name), "bounds")
    wrong = []

    def refused(var, value):
        try:
            fmu.set_parameters({var: value})
        except ComponentError as e:
            fmu.reset()
            return f"{var} = " in str(e) and "is outside its bounds" in str(e)
        return False

    checked = 0
    for var, vtype, lo, hi in bounded_parameters(name):
        if vtype == "Real":
            below, above = np.nextafter(lo, -np.inf), np.nextafter(hi, np.inf)
        else:
            lo, hi = int(lo), int(hi)
            below, above = lo - 1, hi + 1
        for value in (lo, hi):
            try:
                fmu.set_parameters({var: value})
            except ComponentError as e:
                wrong.append(f"{var} = {value!r}, its bound, is refused: {e}")
                fmu.reset()
        for value, side in ((below, "below min"), (above, "above max")):
            if not refused(var, value):
                wrong.append(f"{var} = {value!r} ({side}) is not refused naming it")
        checked += 1
    fmu.terminate()
    assert checked > 0 and wrong == [], "\n".join(wrong)


def test_table_errors_name_the_field(tmp_path):
    bad = tmp_path / "variables.toml"
    bad.write_text('[fmu]\nname = "x"\ninternal_step = "h"\n[variants.x]\n'
                   '[[var]]\nname = "h"\ncausality = "parameter"\nstart = 0.001\nunits = "s"\n')
    with pytest.raises(fmugen.TableError, match=r"var\[0\] \(h\): unknown keys \['units'\]"):
        fmugen.load_model(bad, "x")


def _named_value_enums(header: str) -> dict[str, dict[str, int]]:
    """variable -> {constant: value} from model_vars.h's "Named values of" enums."""
    blocks = re.findall(r"/\* Named values of (\S+) \(variables.toml: values\) \*/\nenum \{\n(.*?)\n\};",
                        header, re.S)
    return {var: {c: int(v) for c, v in re.findall(r"^\s+([A-Z0-9_]+) = (-?\d+),?$", body, re.M)}
            for var, body in blocks}


@pytest.mark.parametrize("name", ALL_FMUS)
def test_named_value_constants_match_the_table(name):
    model = table_model(name)
    with zipfile.ZipFile(fmu_path(name)) as zf:
        header = zf.read("sources/model_vars.h").decode()
    expected = {v.name: {v.value_constant(n): value for n, value in v.values.items()}
                for v in model.variables if v.values}
    assert _named_value_enums(header) == expected
    md = {v.name: v for v in read_model_description(str(fmu_path(name))).modelVariables}
    for var in model.variables:
        for vname, value in var.values.items():
            assert f"{value} = {vname}" in md[var.name].description
        if var.values:  # the C code compares with the names, not with numbers
            for src in (ROOT / "fmus" / FOLDER[name]).glob("*.c"):
                magic = re.findall(rf"V\({var.c_name}\)\s*[!=<>]=?\s*-?\d", src.read_text())
                assert not magic, f"{src.name}: {magic}"


def test_the_named_values_cover_the_integer_selectors():
    """The enumerations in use: a renamed value breaks the C code, so it should break here first."""
    names = {(name, var.name): dict(var.values) for name in ALL_FMUS
             for var in table_model(name).variables if var.values}
    assert names == {
        ("target", "kind"): {"multisine": 0, "circle": 1, "table": 2},
        ("intention_estimator", "mode"): {"goal_integration": 0, "adaptive_impedance": 1},
        ("blf_controller", "mode"): {"region_blf": 0, "impedance": 1, "pd": 2, "tan_blf": 3, "bimanual": 4},
        ("blf_dual", "mode"): {"region_blf": 0, "impedance": 1, "pd": 2, "tan_blf": 3, "bimanual": 4},
        ("human_hand", "mode"): {"tracking": 0, "limb_impedance": 1},
    }


# a variable "mode" (Integer parameter, start 0, bounds [0, 3]) with these fields changed
BAD_VALUES = [
    ({"values": "{ 2bad = 0, ok = 1 }"}, r"values: name '2bad' is not a C identifier"),
    ({"values": "{ a = 0, b = 0 }"}, r"values: b and a both have the value 0"),
    ({"values": "{ a = 0, A = 1 }"}, r"values: names 'a' and 'A' give the same constant"),
    ({"values": "{ a = 0, b = 5 }"}, r"values: b = 5 outside \[0, 3\]"),
    ({"values": "{ a = 0, b = true }"}, r"values: b = True is not an integer"),
    ({"values": "{ a = 0, b = 1.5 }"}, r"values: b = 1.5 is not an integer"),
    ({"values": "{}"}, r"values: must be a non-empty table"),
    ({"values": "[0, 1]"}, r"values: must be a non-empty table"),
    ({"values": "{ a = 1, b = 2 }"}, r"var\[1\] \(mode\): start value 0 is none of the named values \[1, 2\]"),
    ({"values": "{ a = 0 }", "type": '"Real"'}, r"values: only Integer variables take named values, not Real"),
    ({"values": "{ num_scalars = 0 }", "name": '"model"'},
     r"var model: values: num_scalars: constant MODEL_NUM_SCALARS clashes"),
]


@pytest.mark.parametrize("fields, message", BAD_VALUES)
def test_malformed_named_values_are_rejected(tmp_path, fields, message):
    var = {"name": '"mode"', "type": '"Integer"', "causality": '"parameter"', "start": "0",
           "min": "0", "max": "3"} | fields
    bad = tmp_path / "variables.toml"
    bad.write_text('[fmu]\nname = "x"\ninternal_step = "h"\n[variants.x]\n'
                   '[[var]]\nname = "h"\ncausality = "parameter"\nstart = 0.001\n'
                   "[[var]]\n" + "".join(f"{k} = {v}\n" for k, v in var.items()))
    with pytest.raises(fmugen.TableError, match=message) as err:
        fmugen.load_model(bad, "x")
    assert str(bad) in str(err.value)


def test_two_variables_may_not_share_a_constant(tmp_path):
    bad = tmp_path / "variables.toml"
    bad.write_text('[fmu]\nname = "x"\ninternal_step = "h"\n[variants.x]\n'
                   '[[var]]\nname = "h"\ncausality = "parameter"\nstart = 0.001\n'
                   '[[var]]\nname = "a_b"\ntype = "Integer"\ncausality = "parameter"\nstart = 0\n'
                   'values = { c = 0 }\n'
                   '[[var]]\nname = "a"\ntype = "Integer"\ncausality = "parameter"\nstart = 0\n'
                   'values = { b_c = 0 }\n')
    with pytest.raises(fmugen.TableError, match=r"var a: values: b_c: constant A_B_C is also a_b.c's"):
        fmugen.load_model(bad, "x")


@pytest.mark.parametrize("name", ALL_FMUS)
def test_fmpy_compile_rebuilds_the_binary_from_sources(name, tmp_path):
    stripped = tmp_path / f"{name}.fmu"
    with zipfile.ZipFile(fmu_path(name)) as zi, zipfile.ZipFile(stripped, "w") as zo:
        for item in zi.infolist():
            if not item.filename.startswith("binaries/"):
                zo.writestr(item, zi.read(item.filename))
    env = dict(os.environ, PATH=f"{os.path.dirname(sys.executable)}:{os.environ['PATH']}")
    proc = subprocess.run([sys.executable, "-m", "fmpy.cli", "compile", str(stripped)], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    with zipfile.ZipFile(stripped) as zf:
        assert f"binaries/linux64/{name}.so" in zf.namelist()
    results = []
    for path in (fmu_path(name), stripped):
        fmu = FmuComponent(path, "rebuilt")
        inputs, outputs = RUN[name]
        fmu.set_parameters(inputs)
        fmu.initialize(0.0)
        q = fmu.resolve(outputs)
        for k in range(500):
            fmu.step(k * 1e-3, 1e-3)
        results.append(fmu.get_outputs(q))
        fmu.terminate()
    # another compiler invocation (CMake's -O3) may round differently, not more
    np.testing.assert_allclose(results[1], results[0], rtol=1e-12, atol=1e-14)
