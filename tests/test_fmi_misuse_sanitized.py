"""Bad use of each FMU through its C API, under AddressSanitizer and UBSan
(tests/c/fmi_misuse.c, built by `make ctests`)."""
import re
import subprocess

import pytest

from conftest import ALL_FMUS, BUILD

# NAME=VALUE[,NAME=VALUE...][@NAME_THE_ERROR_MUST_MENTION]
BAD_PARAMETERS = {
    "exo_arm": [
        "link[1].mass=-1",                       # negative mass (outside declared bounds)
        "solver_step=0",                         # a step of zero ...
        "solver_step=-0.001",                    # ... or less
        "joint[1].q_min=3",                      # limits with min > max
        "joint[2].q_max=-3@joint[2].q_min",
        "joint[1].q0=5",                         # initial angle outside its limits
        "hand_mass=0",
        "cuff_stiffness=5e6",                    # too stiff for RK4 at 1 ms
        "friction_velocity=0",
        "link[2].inertia[1]=-0.1",               # non-physical inertia
        "link[1].inertia[6]=10@link[1].inertia",  # violates the triangle inequality
        "joint[2].axis[1]=0,joint[2].axis[2]=0,joint[2].axis[3]=0@joint[2].axis[1]",
        "sensor_lag=0.0001",                     # lag faster than RK4 can follow
        "joint[2].coulomb=50",                   # friction smoothing too stiff
        "sensor_noise=-1",
    ],
}
BAD_PARAMETERS["exo_arm5"] = BAD_PARAMETERS["exo_arm"]
BAD_PARAMETERS["exo_dual"] = [c for c in BAD_PARAMETERS["exo_arm"] if not c.startswith("joint[2].axis")] + [
    "joint[4].axis[1]=0,joint[4].axis[2]=0,joint[4].axis[3]=0@joint[4].axis[1]",  # the right arm's first axis
    "joint[5].q0=2",                         # outside the pronation's limits
    "contact_stiffness=1e7",                 # too stiff for RK4 at 1 ms between the pen and the board
    "contact_stiffness=0",
    "contact_damping=3000",                  # its decay too fast for RK4
    "contact_friction_velocity=0",
    "board_radius=0",
    "board_thickness=0",
    "path_radius=0.12@path_radius",          # the circle leaves the board
    "board_inertia[1]=-0.1@board_inertia",
    "board_mass=-1",
]
BAD_PARAMETERS["human_hand"] = [
    "visual_delay=-0.1",                     # a negative delay
    "visual_delay=2.0",                      # beyond its bound, 1 s
    "solver_step=0.0001,visual_delay=0.5@delay buffer holds",  # 5000 samples: longer than the buffer holds
    "visual_delay=0.1234",                   # not a whole number of samples
    "strength=1.5",                          # strength outside 0..1
    "strength=-0.1",
    "K_a=0",
    "design_mass=0",
    "solver_step=0",
    "tremor_frequency=20",                   # outside 4-12 Hz
    "motor_noise=-0.5",
]
BAD_PARAMETERS["intention_estimator"] = [
    "K_e[1]=0",
    "B_e[2]=0",
    "B_e[1]=-1",                             # outside declared bounds
    "mode=2",
    "accel_filter_time=0.0001",              # shorter than a sample
    "K_min=0",                               # K^ is divided by
    "K_max=1@K_min",                         # K_min > K_max
    "mode=1,K_e[1]=6000@K_e[1]",             # initial stiffness outside [K_min, K_max]
    "mode=1,B_e[2]=0.5@B_e[2]",
    "gamma_K=-0.1",
]
BAD_PARAMETERS["blf_dual"] = [
    "mode=3",                                # the planar modes are blf_controller's
    "mode=2@mode",
    "epsilon=0",
    "rho=0",
    "omega_a=0",                             # eq. (29) divides by it
    "lambda_max=0",                          # no inertia model to take it from
    "lambda_min=4@lambda_min",               # beyond lambda_max
    "lambda_min=0@lambda_min",               # no inertia model to take it from
    "K_f=-1",
    "safe_damping[3]=-1",
]
BAD_PARAMETERS["blf_controller"] = [
    "r_safe=0.03",                           # r >= r_safe: the barrier cannot act
    "r=0.08@r_safe",
    "K_i=0",                                 # k_d <= 0
    "N=3",                                   # odd
    "N=1",                                   # outside bounds
    "model_l[2]=0@model_l",
    "mode=4",
    "beta=-1",
    "K_s[1]=-5",
    "epsilon=0",
    "rho=0",
    "omega_a=0",
    "M_d[2]=0,B_d[2]=0@B_d",
    "M_d[1]=0,K_adm[1]=0@K_adm",
    "lambda_max=0.05,lambda_min=0.08@lambda_min",
]




def bad_tables(folder):
    """Malformed CSV tables for the target FMU, written for this run."""
    files = {"missing": folder / "does_not_exist.csv", "garbage": folder / "garbage.csv",
             "time": folder / "time_not_increasing.csv", "nan": folder / "nan.csv", "columns": folder / "columns.csv",
             "short": folder / "one_row.csv"}
    files["garbage"].write_bytes(bytes(range(256)))
    files["time"].write_text("time,x,y\n0,0.1,0.4\n1,0.12,0.4\n1,0.13,0.41\n")
    files["nan"].write_text("0,0.1,0.4\n1,nan,0.4\n")
    files["columns"].write_text("0,0.1\n1,0.2\n")
    files["short"].write_text("0,0.1,0.4\n")
    return [f"kind=2,table_file={files['missing']}@table_file: cannot read {files['missing']}",
            f"kind=2,table_file={files['garbage']}@: expected numbers",
            f"kind=2,table_file={files['time']}@line 4: time does not increase",
            f"kind=2,table_file={files['nan']}@line 2: a value is not finite",
            f"kind=2,table_file={files['columns']}@line 1: expected numbers time,x,y",
            f"kind=2,table_file={files['short']}@at least two rows",
            "kind=2,table_file=relative.csv@no file: resource location",  # the driver passes none
            "f_max=0.01@f_max", "kind=3", "components=0", "components=17", "amplitude=-1"]


@pytest.mark.parametrize("fmu", ALL_FMUS)
def test_misuse_under_sanitizers(fmu, tmp_path):
    binary = BUILD / "ctest" / f"{fmu}_misuse"
    if not binary.exists():
        pytest.fail(f"{binary} is missing: run `make ctests`")
    cases = bad_tables(tmp_path) if fmu == "target" else BAD_PARAMETERS[fmu]
    proc = subprocess.run([str(binary), *cases], capture_output=True, text=True, timeout=300)
    out = proc.stdout + proc.stderr
    assert "Sanitizer" not in out, out[-4000:]
    summary = re.search(r"(\d+) passed, (\d+) failed", proc.stdout)
    assert summary, out[-4000:]
    failures = [line for line in proc.stdout.splitlines() if line.startswith("not ok")]
    assert proc.returncode == 0 and not failures, "\n".join(failures) + "\n" + out[-4000:]
    # every bad parameter produced its own two checks
    assert int(summary.group(1)) >= 2 * len(cases) + 30
