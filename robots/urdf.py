"""Load a kinematic chain from a URDF file: only the kinematic tree (joints, origins, axes, limits)."""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np

from .chain import Joint, KinematicChain, KinematicsError, rpy_pose

__all__ = ["load_urdf"]

_MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}


def _numbers(text: str | None, count: int, default, where: str) -> np.ndarray:
    if text is None:
        return np.asarray(default, dtype=np.float64)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError:
        raise KinematicsError(f"URDF {where}: {text!r} is not {count} numbers") from None
    if values.shape != (count,) or not np.all(np.isfinite(values)):
        raise KinematicsError(f"URDF {where}: expected {count} finite numbers, got {text!r}")
    return values


def load_urdf(source, *, tip: str | None = None, root: str | None = None, base=None, tool=None) -> KinematicChain:
    """The chain from ``root`` (default: the tree's root link) to ``tip`` (default: the only leaf).

    ``source`` is a path or the URDF text. Fixed joints fold into the next joint's origin (or the
    tool transform after the last moving joint); revolute, continuous and prismatic joints
    become chain joints with their limits (continuous: unlimited) and velocity limits.
    """
    text = Path(source).read_text() if not str(source).lstrip().startswith("<") else str(source)
    try:
        robot = ElementTree.fromstring(text)
    except ElementTree.ParseError as error:
        raise KinematicsError(f"URDF is not valid XML: {error}") from None
    if robot.tag != "robot":
        raise KinematicsError(f"URDF root element must be <robot>, got <{robot.tag}>")
    joints = {}
    for element in robot.findall("joint"):
        name = element.get("name", "?")
        kind = element.get("type")
        if kind not in (*_MOVING, "fixed"):
            raise KinematicsError(f"URDF joint {name!r}: unknown joint type {kind!r} "
                                  f"(supported: revolute, continuous, prismatic, fixed)")
        parent, child = element.find("parent"), element.find("child")
        if parent is None or child is None:
            raise KinematicsError(f"URDF joint {name!r} needs <parent link=...> and <child link=...>")
        origin = element.find("origin")
        xyz = _numbers(origin.get("xyz") if origin is not None else None, 3, (0, 0, 0), f"joint {name!r} origin xyz")
        rpy = _numbers(origin.get("rpy") if origin is not None else None, 3, (0, 0, 0), f"joint {name!r} origin rpy")
        axis_element = element.find("axis")
        axis = _numbers(axis_element.get("xyz") if axis_element is not None else None, 3, (1, 0, 0),
                        f"joint {name!r} axis")
        limit = element.find("limit")
        lower, upper, velocity = -np.inf, np.inf, np.inf
        if limit is not None and kind != "continuous":
            lower = float(limit.get("lower", -np.inf))
            upper = float(limit.get("upper", np.inf))
        if limit is not None and limit.get("velocity") is not None:
            velocity = float(limit.get("velocity"))
        joints[child.get("link")] = (name, kind, parent.get("link"), rpy_pose(xyz, rpy), axis, lower, upper, velocity)
    if not joints:
        raise KinematicsError("URDF has no joints")
    parents = {child: spec[2] for child, spec in joints.items()}
    links = set(parents) | set(parents.values())
    roots = sorted(links - set(parents))
    leaves = sorted(links - set(parents.values()))
    root = root or (roots[0] if len(roots) == 1 else None)
    if root is None:
        raise KinematicsError(f"URDF has several root links {roots}: name one with root=")
    if tip is None:
        if len(leaves) != 1:
            raise KinematicsError(f"URDF has several leaf links {leaves}: name the chain's end with tip=")
        tip = leaves[0]
    if tip not in links:
        raise KinematicsError(f"URDF has no link {tip!r} (links: {sorted(links)})")
    path, link = [], tip
    while link != root:
        if link not in joints:
            raise KinematicsError(f"link {tip!r} does not descend from root {root!r}")
        path.append(joints[link])
        link = joints[link][2]
    path.reverse()
    chain_joints, pending = [], np.eye(4)
    for name, kind, _parent, origin, axis, lower, upper, velocity in path:
        if kind == "fixed":
            pending = pending @ origin
            continue
        chain_joints.append(Joint(_MOVING[kind], tuple(axis), pending @ origin, np.eye(4), lower, upper,
                                  velocity, name=name))
        pending = np.eye(4)
    if not chain_joints:
        raise KinematicsError(f"the chain from {root!r} to {tip!r} has no moving joint")
    tool = pending if tool is None else pending @ np.asarray(tool, dtype=np.float64)
    return KinematicChain(chain_joints, base=base, tool=tool, name=robot.get("name", "urdf"))
