"""Read a serial-chain URDF into the exo_arm FMU's parameter start values.

fmugen calls :func:`start_values` while generating each variant, so the URDF
files in ``urdf/`` are the single source of the default geometry, inertia and
limits. The tests load the same files into pinocchio.

The reader is strict where pinocchio's parser is lenient: a link without a
complete ``<inertial>`` element is an error here, never a silent zero.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path


class UrdfError(Exception):
    """The URDF is not a serial chain of revolute joints with complete inertials."""


@dataclass
class Joint:
    name: str
    origin_xyz: list[float]
    origin_rpy: list[float]
    axis: list[float]
    lower: float
    upper: float
    effort: float


@dataclass
class Link:
    name: str
    mass: float
    com: list[float]
    inertia: list[float]  # ixx, ixy, ixz, iyy, iyz, izz about the centre of mass


def _floats(text: str | None, count: int, where: str) -> list[float]:
    if text is None:
        raise UrdfError(f"{where}: missing")
    values = [float(x) for x in text.split()]
    if len(values) != count:
        raise UrdfError(f"{where}: expected {count} numbers, got {text!r}")
    return values


def _origin(elem, where):
    o = elem.find("origin")
    if o is None:
        return [0.0] * 3, [0.0] * 3
    return _floats(o.get("xyz", "0 0 0"), 3, f"{where} origin xyz"), _floats(o.get("rpy", "0 0 0"), 3, f"{where} origin rpy")


def read_chain(path: str | Path) -> tuple[list[Joint], list[Link], list[float]]:
    """Joints and child links from the root to the tip, and the tip offset
    (the fixed joint to the cuff, in the last moving link's frame)."""
    root = ET.parse(path).getroot()
    joints = {j.find("parent").get("link"): j for j in root.findall("joint")}
    links = {l.get("name"): l for l in root.findall("link")}
    children = {j.find("child").get("link") for j in root.findall("joint")}
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise UrdfError(f"{path}: expected one root link, found {roots}")
    out_joints, out_links, tip = [], [], None
    current = roots[0]
    while current in joints:
        j = joints[current]
        jname = j.get("name")
        child = j.find("child").get("link")
        xyz, rpy = _origin(j, f"{path}: joint {jname}")
        if j.get("type") == "fixed":
            if rpy != [0.0, 0.0, 0.0]:
                raise UrdfError(f"{path}: joint {jname}: the end-effector frame must not be rotated")
            tip = xyz
            current = child
            if current in joints:
                raise UrdfError(f"{path}: joint {jname}: a fixed joint is only allowed at the tip")
            break
        if j.get("type") != "revolute":
            raise UrdfError(f"{path}: joint {jname}: only revolute joints are supported")
        limit = j.find("limit")
        if limit is None:
            raise UrdfError(f"{path}: joint {jname}: missing <limit>")
        out_joints.append(Joint(jname, xyz, rpy, _floats(j.find("axis").get("xyz"), 3, f"{path}: joint {jname} axis"),
                                float(limit.get("lower")), float(limit.get("upper")), float(limit.get("effort"))))
        link = links[child]
        inertial = link.find("inertial")
        where = f"{path}: link {child} inertial"
        if inertial is None or inertial.find("mass") is None or inertial.find("inertia") is None:
            raise UrdfError(f"{where}: missing or incomplete")
        com, irpy = _origin(inertial, where)
        if irpy != [0.0, 0.0, 0.0]:
            raise UrdfError(f"{where}: rotated inertial frames are not supported")
        ie = inertial.find("inertia")
        inertia = [float(ie.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")]
        out_links.append(Link(child, float(inertial.find("mass").get("value")), com, inertia))
        current = child
    if tip is None:
        raise UrdfError(f"{path}: the chain must end in a fixed joint to the cuff frame")
    return out_joints, out_links, tip


def start_values(fmu_dir: Path, variant: dict) -> dict:
    """Start values of the geometry, inertia and limit parameters, for fmugen."""
    joints, links, tip = read_chain(Path(fmu_dir) / variant["urdf"])
    n = variant["dims"]["n"]
    if len(joints) != n:
        raise UrdfError(f"{variant['urdf']}: has {len(joints)} joints, the variant says n = {n}")
    return {**chain_values(joints, links), "ee_offset": tip}


def chain_values(joints, links) -> dict:
    """The per-joint and per-link start values of a chain (every arm variant's)."""
    return {
        "joint.origin_xyz": [j.origin_xyz for j in joints],
        "joint.origin_rpy": [j.origin_rpy for j in joints],
        "joint.axis": [j.axis for j in joints],
        "joint.q_min": [j.lower for j in joints],
        "joint.q_max": [j.upper for j in joints],
        "joint.tau_max": [j.effort for j in joints],
        "link.mass": [l.mass for l in links],
        "link.com": [l.com for l in links],
        "link.inertia": [l.inertia for l in links],
    }
