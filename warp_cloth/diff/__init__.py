"""Gradients through a whole run: ``value_and_grad`` (reverse mode on ``wp.Tape``), its losses and its memory.

    import warp_cloth as wc
    loss, grads = wc.diff.value_and_grad(scene, wc.diff.PositionLoss(target), ["k_structural", "density"],
                                         duration=0.2, dt=1e-3)

Differentiable: symplectic Euler with springs, air drag, gravity, wind, pins, grippers carrying
particles along their paths, the ground plane and sphere/box/capsule/mesh colliders (static or moving)
with Coulomb friction, self-collision (``self_collision=True``: particle pairs and particle-triangle
contact), and Provot strain limiting, with
respect to ``PARAMETERS`` (every Material field, ground and collider friction, initial positions
and velocities, wind, gripper path waypoints). At the non-smooth points (contact projections,
friction's stick/slip switch, the strain limiter's active set) the derivative is that of the branch
taken: see kernels/diff_step.py, kernels/diff_contact.py and kernels/diff_triangles.py. ``DepthLoss``
and ``SilhouetteLoss`` compare the cloth with what a camera saw through a smooth surrogate of the
ray caster (render_losses.py).
"""

from .drive import gripper_waypoints
from .fitting import FITTABLE, FitResult, fit
from .losses import ChamferLoss, KeypointLoss, Loss, PositionLoss
from .problem import CONTACT_PARAMETERS, MATERIAL_FIELDS, PARAMETERS
from .render_losses import DepthLoss, SilhouetteLoss, soft_render
from .run import DIFFERENTIABLE_INTEGRATORS, memory_estimate, value_and_grad

__all__ = ["CONTACT_PARAMETERS", "DIFFERENTIABLE_INTEGRATORS", "FITTABLE", "MATERIAL_FIELDS", "PARAMETERS",
           "ChamferLoss", "DepthLoss", "FitResult", "KeypointLoss", "Loss", "PositionLoss", "SilhouetteLoss", "fit",
           "gripper_waypoints", "memory_estimate", "soft_render", "value_and_grad"]
