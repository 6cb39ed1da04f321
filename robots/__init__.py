"""Rigid kinematic chains (UR5, Mitsubishi RV-M1), installed as ``warp_cloth.robots``.

The arms, kinematics and grippers are the robot issue's work; this package holds the place the
design fixes for them.
"""
