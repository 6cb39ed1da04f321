"""The "gripper" action: robot arms (UR5 or RV-M1) move their grippers by end-effector displacements,
solved by inverse kinematics for every arm of every world in one kernel launch per step.

The action of one environment is ``(A, 4)`` float32, one row per arm (A = the task's pickers: 1 for
Hang, 2 otherwise), in the world frame (z up, metres, the garment centred on the floor at the origin):

| column | what | unit | bounds |
|---|---|---|---|
| 0, 1, 2 | dx, dy, dz: the tool tip's displacement this step | m | +-``max_displacement`` |
| 3 | grip: > 0.5 closed (holds), <= 0.5 open (lets go) | - | 0 .. 1 |

This is SoftGym's ``Picker`` action (softgym/action_space/action_space.py: ``[dx, dy, dz, pick]`` per
picker, pick > 0.5 holds) carried out by an arm. Each step the arm's commanded tip is its tip now
plus the displacement, clipped to the task's workspace (the picker's box); the kernel
(``kernels/arm_ik.py``) follows the straight line to it at PICKER_FRAMES waypoints, one per frame,
with the tool pointing straight down (world -z; the turn about the vertical is free). A gripper
that is closed and holds nothing takes the nearest particle within reach of its tip at the start
of each frame (as a picker does); a held particle moves with the tip. Opening lets go first.

Reachability: a waypoint the arm cannot reach (beyond its reach or its joint limits) is clamped:
the arm stops at the closest pose the solver finds and the next step starts from there. Every
step's ``info`` reports it per world and arm: ``info["arm_unreachable"]`` (W, A) bool, True where
the last step's path was not met within the tolerances, and ``info["arm_error"]`` (W, A) [m], the
largest distance between the tip and its commanded path. ``info["arm_joints"]`` (W, A, dof) [rad]
holds the joint angles.

Arms (``arm=``): "UR5" (a 0.1 m gripper, as wc.tasks) or "RV-M1" (0.05 m), on the x axis either side
of the workspace, facing its centre (one arm: the +x side). A UR5 stands on a 0.3 m pedestal 0.3 m
beyond the workspace's half width; an RV-M1 (a table-top arm that points down only 0.2-0.35 m from
its waist at base height) on the floor, 0.3 m from the centre or the half width if that is more, so
it reaches small garments only (a start it cannot reach is reported at the reset, as above).
``arm_bases`` (one 4x4 pose or [x, y, z, yaw] per arm) places them instead. ``make`` refuses
``action="gripper"`` (naming ``action``) when an arm cannot reach the floor at the workspace centre.
"""

from __future__ import annotations

import numpy as np
import warp as wp

from .._output import check_device, compile_notice
from .._validate import check_choice, check_number
from ..errors import ConfigurationError
from ..kernels import arm_ik, kinematics
from ..poses import base_pose
from ..robots import RVM1, UR5

__all__ = ["ARMS", "TOOL_AXIS", "GripperArms"]

ARMS = {"UR5": (UR5, 0.1), "RV-M1": (RVM1, 0.05)}
"""Arm models by name: (factory, gripper length [m] from the flange to the tip)."""
TOOL_AXIS = np.array([0.0, 0.0, -1.0])
"""Where the tool points (world frame): straight down."""
_HOME = {"UR5": [0.0, -1.2, 1.6, -2.0, -1.57, 0.0], "RV-M1": [0.0, 0.9, -1.4, -1.07, 0.0]}
# (clearance beyond the workspace's half width [m], nearest distance from the centre [m], base height [m]): the
# RV-M1 points down only 0.2-0.35 m from its waist at its base's height, so it stands 0.3 m from the centre.
_PEDESTAL = {"UR5": (0.3, 0.0, 0.3), "RV-M1": (0.0, 0.3, 0.0)}
_RESTARTS = 16
POSITION_TOLERANCE = 1e-5  # [m]
AXIS_TOLERANCE = 1e-4  # [rad]


def _layout(name: str, count: int, workspace: tuple) -> list:
    """Base poses (4x4) of ``count`` arms beside the workspace box, facing its centre (yaw: base x inwards)."""
    low, high = workspace
    clearance, nearest, height = _PEDESTAL[name]
    reach = max(0.5 * float(max(high[0] - low[0], high[1] - low[1])) + clearance, nearest)
    sides = [1.0] if count == 1 else [-1.0, 1.0]
    return [base_pose([side * reach, 0.0, height, 0.0 if side < 0 else np.pi]) for side in sides[:count]]


class GripperArms:
    """The arms of every world of a ClothVectorEnv: one model, one base per arm, joint state per world.

    q: (W, A, dof) float64 [rad]; tips: (W, A, 3) float64 [m], the tool tips now.
    """

    def __init__(self, task, num_envs: int, device, *, arm: str = "UR5", arm_bases=None,
                 max_displacement: float | None = None):
        self.name = check_choice("arm", arm, list(ARMS))
        factory, length = ARMS[self.name]
        self.count = task.pickers
        self.workspace = tuple(np.asarray(v, dtype=np.float64) for v in task.workspace())
        if arm_bases is None:
            bases = _layout(self.name, self.count, self.workspace)
        else:
            if isinstance(arm_bases, (str, bytes)) or not hasattr(arm_bases, "__len__") or len(arm_bases) != self.count:
                raise ConfigurationError(f"arm_bases must give {self.count} arm base pose(s) (4x4 or [x, y, z, yaw]), "
                                         f"one per arm of {task.name}, got {arm_bases!r}")
            bases = [base_pose(b) for b in arm_bases]
        tool = np.eye(4)
        tool[2, 3] = length
        self.chains = [factory(base=b, tool=tool) for b in bases]
        self.dof = self.chains[0].dof
        scale = task.scale
        self.max_displacement = 0.1 * scale if max_displacement is None else check_number(
            "max_displacement", max_displacement, 0.0, low_open=True, unit="m")
        self.num_envs = num_envs
        self.device = check_device(device)
        compile_notice((arm_ik,), self.device)  # its first launch compiles the IK kernel
        self._arrays()
        self.q = np.tile(np.asarray(_HOME[self.name], dtype=np.float64), (num_envs, self.count, 1))
        self.tips = np.zeros((num_envs, self.count, 3))
        self.error = np.zeros((num_envs, self.count))
        self.unreachable = np.zeros((num_envs, self.count), dtype=bool)
        self._check_reach(task)

    # --- the kernel's inputs --------------------------------------------------------------------
    def _arrays(self) -> None:
        chain, device = self.chains[0], self.device
        self.kernel_chain = kinematics.Chain()
        self.kernel_chain.dof = chain.dof
        for field, values, dtype in (("pre", [j.pre for j in chain.joints], wp.mat44d),
                                     ("post", [j.post for j in chain.joints], wp.mat44d),
                                     ("axis", [j.axis for j in chain.joints], wp.vec3d),
                                     ("revolute", [int(j.kind == "revolute") for j in chain.joints], wp.int32),
                                     ("lower", chain.lower, wp.float64), ("upper", chain.upper, wp.float64)):
            setattr(self.kernel_chain, field, wp.array(np.asarray(values), dtype=dtype, device=device))
        self.kernel_chain.base = wp.mat44d(*np.eye(4).reshape(-1))  # each thread takes its arm's from ``bases``
        self.kernel_chain.tool = wp.mat44d(*chain.tool.reshape(-1))
        self.bases = wp.array(np.stack([c.base for c in self.chains]), dtype=wp.mat44d, device=device)
        u = np.array([1.0, 0.0, 0.0])
        self.across = (wp.vec3d(*u), wp.vec3d(*np.cross(TOOL_AXIS, u)))
        low = np.where(np.isfinite(chain.lower), chain.lower, -np.pi)
        high = np.where(np.isfinite(chain.upper), chain.upper, np.pi)
        rng = np.random.default_rng(0)  # fixed: the restarts never touch a world's stream
        self.restarts = wp.array(rng.uniform(low, high, (_RESTARTS, chain.dof)), dtype=wp.float64, device=device)
        self.no_restarts = wp.zeros((0, chain.dof), dtype=wp.float64, device=device)

    def _settings(self, iterations: int) -> kinematics.Settings:
        settings = kinematics.Settings()
        settings.position_tolerance = POSITION_TOLERANCE
        settings.rotation_tolerance = AXIS_TOLERANCE
        settings.iterations = iterations
        settings.damping = 0.05
        settings.full_pose = 0
        return settings

    def solve(self, q: np.ndarray, start: np.ndarray, goal: np.ndarray, frames: int, *,
              restarts: bool = False) -> tuple:
        """One launch: every row b of ``q`` (B, dof) [rad] follows the line ``start[b]`` -> ``goal[b]`` (B, 3)
        [m] in ``frames`` waypoints (rows are world-major: arm b % A). Returns (q (B, dof), tips (B, frames,
        3) [m], errors (B,) [m], reached (B,) bool)."""
        device, rows = self.device, len(q)
        q_out = wp.zeros((rows, self.dof), dtype=wp.float64, device=device)
        tips = wp.zeros((rows, frames), dtype=wp.vec3d, device=device)
        errors = wp.zeros(rows, dtype=wp.float64, device=device)
        reached = wp.zeros(rows, dtype=wp.int32, device=device)
        arm_ik.track_tool_paths_launch(
            self.kernel_chain, self._settings(200 if restarts else 50), self.bases,
            wp.array(q, dtype=wp.float64, device=device), self.restarts if restarts else self.no_restarts,
            wp.array(start, dtype=wp.vec3d, device=device), wp.array(goal, dtype=wp.vec3d, device=device),
            wp.vec3d(*TOOL_AXIS), *self.across, q_out, tips, errors, reached)
        return q_out.numpy(), tips.numpy(), errors.numpy(), reached.numpy().astype(bool)

    def _check_reach(self, task) -> None:
        """Refuse the task when an arm cannot reach the floor under the workspace centre (where the garment
        lies) pointing down."""
        low, high = self.workspace
        floor = np.array([0.5 * (low[0] + high[0]), 0.5 * (low[1] + high[1]), task.material.thickness])
        home = np.asarray(_HOME[self.name], dtype=np.float64)
        _, _, errors, reached = self.solve(np.tile(home, (self.count, 1)), np.tile(floor, (self.count, 1)),
                                           np.tile(floor, (self.count, 1)), 1, restarts=True)
        if not reached.all():
            raise ConfigurationError(
                f'action="gripper": the {self.name} arm(s) cannot reach the floor at the centre of {task.name}\'s '
                f"workspace ({np.round(floor, 3).tolist()} m; off by {errors.max():.3g} m); use action=\"picker\", "
                'another arm= ("UR5", "RV-M1") or arm_bases=')

    # --- the action's bounds, episodes and steps ---------------------------------------------------
    def bounds(self) -> tuple:
        """The single environment's action box (low, high), each (A, 4)."""
        d = self.max_displacement
        return np.tile([-d, -d, -d, 0.0], (self.count, 1)), np.tile([d, d, d, 1.0], (self.count, 1))

    def start(self, env, worlds: list) -> None:
        """At an episode's start: each arm of ``worlds`` moves (IK from home, with restarts) to its picker's
        start position, which then becomes the tool tip it reached."""
        worlds = np.asarray(worlds, dtype=np.int64)
        targets = env.pickers.position[worlds].reshape(-1, 3)
        home = np.tile(np.asarray(_HOME[self.name], dtype=np.float64), (len(targets), 1))
        q, tips, errors, reached = self.solve(home, targets, targets, 1, restarts=True)
        shape = (len(worlds), self.count)
        self.q[worlds] = q.reshape(*shape, self.dof)
        self.tips[worlds] = tips[:, -1].reshape(*shape, 3)
        self.error[worlds] = errors.reshape(shape)
        self.unreachable[worlds] = ~reached.reshape(shape)
        env.pickers.position[worlds] = self.tips[worlds]

    def act(self, env, actions: np.ndarray, frames: int) -> None:
        """Carry out one step's actions (W, A, 4), already clipped to ``bounds``, over ``frames`` frames."""
        pickers, sim = env.pickers, env.sim
        wants = actions[..., 3] > 0.5
        pickers.release(~wants)
        low, high = self.workspace
        goal = np.clip(self.tips + actions[..., :3], low, high)
        q, tips, errors, reached = self.solve(self.q.reshape(-1, self.dof), self.tips.reshape(-1, 3),
                                              goal.reshape(-1, 3), frames)
        shape = (self.num_envs, self.count)
        path = tips.reshape(*shape, frames, 3)
        for frame in range(frames):  # as Pickers.move, along the arms' tips: device work only (kernels/pickers.py)
            here = pickers.position.copy()
            there = path[:, :, frame]
            if np.any(wants & (pickers.held < 0)):
                pickers.pick_nearest(wants)
            pickers.carry((there - here) / pickers.frame_time)
            sim.step(pickers.frame_substeps)
            pickers.position = there.copy()
        pickers.stop()
        sim.check()
        self.q = q.reshape(*shape, self.dof)
        self.tips = path[:, :, -1].copy()
        self.error = errors.reshape(shape)
        self.unreachable = ~reached.reshape(shape)

    def infos(self) -> dict:
        """The reachability of the last step (or episode start) per world and arm, with Gymnasium's masks."""
        ones = np.ones(self.num_envs, dtype=bool)
        return {"arm_unreachable": self.unreachable.copy(), "_arm_unreachable": ones,
                "arm_error": self.error.copy(), "_arm_error": ones.copy(),
                "arm_joints": self.q.copy(), "_arm_joints": ones.copy()}
