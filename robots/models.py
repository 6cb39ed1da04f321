"""Built-in arm models as data: Universal Robots UR5 (CB3) and Mitsubishi Movemaster RV-M1."""

from __future__ import annotations

import numpy as np

from .chain import KinematicChain

__all__ = ["RVM1", "UR5"]

# UR5 CB3, standard DH: Universal Robots, "Parameters for calculations of kinematics and dynamics"
# (support article, UR5 CB-series). a [m], alpha [rad], d [m], theta offset [rad].
UR5_DH = np.array([
    [0.0, np.pi / 2, 0.089159, 0.0],
    [-0.425, 0.0, 0.0, 0.0],
    [-0.39225, 0.0, 0.0, 0.0],
    [0.0, np.pi / 2, 0.10915, 0.0],
    [0.0, -np.pi / 2, 0.09465, 0.0],
    [0.0, 0.0, 0.0823, 0.0],
])
UR5_JOINT_RANGE = 2.0 * np.pi  # +-360 deg on every joint (UR5 user manual, technical specifications)
UR5_JOINT_SPEED = np.deg2rad(180.0)  # 180 deg/s on every joint (same source)

# Mitsubishi Movemaster RV-M1 (5 axes). From the RV-M1 industrial micro-robot instruction manual:
# upper arm 250 mm, forearm 160 mm; ranges waist 300 deg, shoulder 130 deg, elbow 110 deg,
# wrist pitch +-90 deg, wrist roll +-180 deg. ESTIMATED here (the manual's drawing, not a table):
# shoulder height above the base 300 mm, wrist-to-flange 72 mm, and where each range sits
# (waist +-150 deg; shoulder -30..+100 deg; elbow -110..0 deg); speeds 120 deg/s.
RVM1_SHOULDER_HEIGHT = 0.300  # estimated
RVM1_UPPER_ARM = 0.250
RVM1_FOREARM = 0.160
RVM1_WRIST_TO_FLANGE = 0.072  # estimated
RVM1_DH = np.array([
    [0.0, np.pi / 2, RVM1_SHOULDER_HEIGHT, 0.0],  # waist
    [RVM1_UPPER_ARM, 0.0, 0.0, 0.0],  # shoulder
    [RVM1_FOREARM, 0.0, 0.0, 0.0],  # elbow
    [0.0, np.pi / 2, 0.0, np.pi / 2],  # wrist pitch
    [0.0, 0.0, RVM1_WRIST_TO_FLANGE, 0.0],  # wrist roll
])
RVM1_LOWER = np.deg2rad([-150.0, -30.0, -110.0, -90.0, -180.0])
RVM1_UPPER = np.deg2rad([150.0, 100.0, 0.0, 90.0, 180.0])
RVM1_JOINT_SPEED = np.deg2rad(120.0)  # estimated


def UR5(base=None, tool=None) -> KinematicChain:  # noqa: N802 - named like the product
    """A UR5 (CB3) with its DH table, +-2 pi limits and 180 deg/s; ``base`` places it in the world (4x4)."""
    n = len(UR5_DH)
    return KinematicChain.from_dh(UR5_DH, lower=np.full(n, -UR5_JOINT_RANGE), upper=np.full(n, UR5_JOINT_RANGE),
                                  velocity_limits=np.full(n, UR5_JOINT_SPEED), base=base, tool=tool, name="UR5")


def RVM1(base=None, tool=None) -> KinematicChain:  # noqa: N802 - named like the product
    """A Mitsubishi RV-M1 (5 joints); see RVM1_* for the sources and which numbers are estimated."""
    return KinematicChain.from_dh(RVM1_DH, lower=RVM1_LOWER, upper=RVM1_UPPER,
                                  velocity_limits=np.full(len(RVM1_DH), RVM1_JOINT_SPEED), base=base, tool=tool,
                                  name="RV-M1")
