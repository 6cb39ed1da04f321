"""The per-particle model and world constants that every particle pass reads, as one struct."""

import warp as wp

from .contact import resolve_ground_contact


@wp.struct
class ParticleModel:
    """Particle constants and the world around them (the run's inverse masses are ``ControlInputs.inv_mass``).

    drag: air drag coefficient [kg s^-1], shape [particle_count]; read only if drag_enabled.
    gravity: acceleration [m s^-2].
    ground_enabled: 1 if the plane z = ground_height [m] is solid.
    contact_radius: particles rest this far [m] above the ground.
    ground_friction: Coulomb coefficient.
    """

    drag: wp.array(dtype=float)
    drag_enabled: int
    gravity: wp.vec3
    ground_enabled: int
    ground_height: float
    contact_radius: float
    ground_friction: float


@wp.struct
class ControlInputs:
    """What the world imposes this step, read by every particle pass.

    wind: air velocity [m s^-1], shape [1].
    pin_velocity: velocity [m s^-1] of each pinned particle (a gripper moving it), shape
        [particle_count]; ignored for free particles.
    inv_mass: inverse masses this step [kg^-1], shape [particle_count]; 0 = held (pinned,
        grasped or frozen). The run's, not the Model's: grasping changes it.
    """

    wind: wp.array(dtype=wp.vec3)
    pin_velocity: wp.array(dtype=wp.vec3)
    inv_mass: wp.array(dtype=float)


@wp.func
def move_pinned(control: ControlInputs, p: int, x0: wp.vec3, dt: float):
    """A pinned particle moves with its prescribed velocity; at zero velocity it stays put to the bit."""
    velocity = control.pin_velocity[p]
    return x0 + velocity * dt, velocity


@wp.func
def apply_ground(model: ParticleModel, x: wp.vec3, v: wp.vec3):
    """Ground contact for one particle if the scene has a ground; returns position and velocity."""
    if model.ground_enabled == 0:
        return x, v
    return resolve_ground_contact(x, v, model.ground_height, model.contact_radius, model.ground_friction)


@wp.func
def end_step(particles: ParticleModel, control: ControlInputs, p: int, x0: wp.vec3, x1: wp.vec3, v1: wp.vec3,
             dt: float):
    """A step's end for particle p: (x1, v1) after ground contact, or for a pinned p its pin's motion from x0."""
    if control.inv_mass[p] == 0.0:
        return move_pinned(control, p, x0, dt)
    return apply_ground(particles, x1, v1)
