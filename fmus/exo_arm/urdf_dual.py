"""Read exo_dual's two URDFs (the left arm with the pen, the right arm with the board)
into the FMU's parameter start values; fmugen calls :func:`start_values` for the
exo_dual variant (its ``start_hook``).

Each URDF is a serial chain of revolute joints from the base (the subject's torso frame,
shared by both arms) with fixed frames on its last link:
- left: ``cuff`` (the hand point) and ``pen_tip`` (origin at the tip, z along the pen);
- right: ``cuff`` and ``board`` (origin at the centre of the top face, z its outward
  normal), whose link carries the board's ``<inertial>`` and a ``<visual>`` cylinder
  giving its radius and thickness.
The joints of both arms become one table, left first (paper B's q = [q_A, q_B]). As in
urdf_chain.py, a malformed inertial is an error, never a silent zero.
"""
from __future__ import annotations

import importlib.util
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

_spec = importlib.util.spec_from_file_location("exo_arm_urdf_chain", Path(__file__).with_name("urdf_chain.py"))
_chain = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = _chain  # its dataclasses look themselves up here
_spec.loader.exec_module(_chain)
UrdfError = _chain.UrdfError


def _inertial(link, where):
    inertial = link.find("inertial")
    if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
        raise UrdfError(f"{where}: missing or incomplete <inertial>")
    com, rpy = _chain._origin(inertial, where)
    if rpy != [0.0, 0.0, 0.0]:
        raise UrdfError(f"{where}: rotated inertial frames are not supported")
    ie = inertial.find("inertia")
    return (float(inertial.find("mass").get("value")), com,
            [float(ie.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")])


def read_arm(path: str | Path, frames: tuple[str, ...]):
    """(joints, links, {frame: (xyz, rpy, link element)}) of one arm: the revolute chain
    from the root, and the named fixed frames on its last link."""
    root = ET.parse(path).getroot()
    links = {l.get("name"): l for l in root.findall("link")}
    children = {j.find("child").get("link") for j in root.findall("joint")}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise UrdfError(f"{path}: expected one root link, found {roots}")
    by_parent: dict[str, list] = {}
    for j in root.findall("joint"):
        by_parent.setdefault(j.find("parent").get("link"), []).append(j)
    joints, out_links, current = [], [], roots[0]
    while True:
        revolute = [j for j in by_parent.get(current, []) if j.get("type") == "revolute"]
        others = [j for j in by_parent.get(current, []) if j.get("type") not in ("revolute", "fixed")]
        if others:
            raise UrdfError(f"{path}: joint {others[0].get('name')}: only revolute and fixed joints are supported")
        if not revolute:
            break
        if len(revolute) > 1:
            raise UrdfError(f"{path}: link {current}: the arm must be a serial chain")
        j = revolute[0]
        name = j.get("name")
        xyz, rpy = _chain._origin(j, f"{path}: joint {name}")
        limit = j.find("limit")
        if limit is None:
            raise UrdfError(f"{path}: joint {name}: missing <limit>")
        joints.append(_chain.Joint(name, xyz, rpy, _chain._floats(j.find("axis").get("xyz"), 3, f"{path}: joint {name} axis"),
                                   float(limit.get("lower")), float(limit.get("upper")), float(limit.get("effort"))))
        current = j.find("child").get("link")
        mass, com, inertia = _inertial(links[current], f"{path}: link {current}")
        out_links.append(_chain.Link(current, mass, com, inertia))
    fixed = {}
    for j in by_parent.get(current, []):
        xyz, rpy = _chain._origin(j, f"{path}: joint {j.get('name')}")
        fixed[j.get("name")] = (xyz, rpy, links[j.find("child").get("link")])
    for name in frames:
        if name not in fixed:
            raise UrdfError(f"{path}: the last link {current} needs a fixed joint {name!r}")
    return joints, out_links, fixed


def start_values(fmu_dir: Path, variant: dict) -> dict:
    """Start values of the geometry, inertia, limit, pen and board parameters, for fmugen."""
    left = read_arm(Path(fmu_dir) / variant["urdf_left"], ("cuff", "pen_tip"))
    right = read_arm(Path(fmu_dir) / variant["urdf_right"], ("cuff", "board"))
    dims = variant["dims"]
    for (joints, _, _), key, name in ((left, "nA", "urdf_left"), (right, "nB", "urdf_right")):
        if len(joints) != dims[key]:
            raise UrdfError(f"{variant[name]}: has {len(joints)} joints, the variant says {key} = {dims[key]}")
    joints, links = left[0] + right[0], left[1] + right[1]
    if left[2]["cuff"][1] != [0.0, 0.0, 0.0] or right[2]["cuff"][1] != [0.0, 0.0, 0.0]:
        raise UrdfError("the cuff frames must not be rotated")
    board_xyz, board_rpy, board_link = right[2]["board"]
    where = f"{variant['urdf_right']}: link {board_link.get('name')}"
    board_mass, board_com, board_inertia = _inertial(board_link, where)
    cylinder = board_link.find("visual/geometry/cylinder")
    if cylinder is None:
        raise UrdfError(f"{where}: needs a <visual> cylinder (the board's radius and thickness)")
    pen_xyz, pen_rpy, _ = left[2]["pen_tip"]
    return {
        **_chain.chain_values(joints, links),
        "arm.cuff_offset": [left[2]["cuff"][0], right[2]["cuff"][0]],
        "pen_xyz": pen_xyz,
        "pen_rpy": pen_rpy,
        "board_xyz": board_xyz,
        "board_rpy": board_rpy,
        "board_mass": board_mass,
        "board_com": board_com,
        "board_inertia": board_inertia,
        "board_radius": float(cylinder.get("radius")),
        "board_thickness": float(cylinder.get("length")),
    }
