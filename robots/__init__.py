"""Rigid kinematic chains (UR5, Mitsubishi RV-M1), installed as ``warp_cloth.robots``.

Joints from DH rows or URDF-style origins, forward kinematics, geometric Jacobians and damped
least-squares inverse kinematics; Cartesian paths (lines, arcs) as joint trajectories within the
joints' speed limits. Grippers and tasks are the robot issue's next steps.
"""

from .chain import Joint, KinematicChain, KinematicsError, UnreachableTarget, rpy_pose
from .models import RVM1, UR5
from .trajectory import Arc, JointTrajectory, Line
from .urdf import load_urdf

__all__ = [
    "RVM1", "UR5", "Arc", "Joint", "JointTrajectory", "KinematicChain", "KinematicsError", "Line", "UnreachableTarget",
    "load_urdf",
    "rpy_pose",
]
