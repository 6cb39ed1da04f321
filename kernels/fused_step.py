"""A small cloth's symplectic or forward Euler steps on the CPU, several in one single-thread launch.

On one CPU thread a small cloth's step is launch-bound: every launch costs about 5 us before its
first particle, and a 50-particle step is otherwise ~30 us of arithmetic. ``fused_euler_steps``
runs the CPU step's passes in their order, each the very function its own launch runs, so the
result is the same to the bit:

1. ``integrate.euler_serial_*_pass``: springs, drag, gravity, update, ground (``integrate_euler_serial*``);
2. ``strain_limit.limit_strain_pass``: every sweep and the velocity correction (``limit_strain_serial``);
3. self-contact through the neighbour lists: ``neighbours.check_particle`` for every particle
   (``neighbour_check``) and ``neighbours.close_check`` (``neighbour_spread``), then
   ``neighbours.listed_contact`` (``self_contact_listed``) and ``self_contact.apply_contact``
   (``apply_self_contact``) for every particle in index order, as the CPU runs those launches' threads;
4. colliders: ``colliders.advance_pose`` for each collider if any moves (``advance_collider_poses``),
   then ``colliders.collide_particle`` for every particle (``collide_with_colliders``);

and repeats them ``requested[0]`` times, reading state a and writing b, then back. A rebuild of the
neighbour lists (hash table, lists) stays on the host: when the check raises the rebuild flag, the
launch stops there, after that step's passes 1 and 2 and the check, and says so in ``progress``; the
host rebuilds the lists as recorded (reach, hash, lists) and launches again, resuming that step at its
listed contact (the recorded plan's own order: its second check would find what the first found).
"""

from typing import Any

import warp as wp

from .colliders import Colliders, advance_pose, collide_particle
from .forces import CsrSprings, LatticeSprings, PackedCsrSprings
from .hashing import SpatialHash
from .integrate import euler_serial_lattice_pass, euler_serial_rows_pass
from .launch import launch
from .neighbours import NeighbourLists, check_particle, close_check, listed_contact
from .particles import ControlInputs, ParticleModel
from .self_contact import SelfContact, apply_contact
from .strain_limit import limit_strain_pass

__all__ = ["FusedColliders", "FusedContact", "fused_euler_steps", "launch_fused_steps"]

# Forward simulation only: no adjoint code, which halves compile time.
wp.set_module_options({"enable_backward": False})


@wp.struct
class FusedContact:
    """Self-contact as the fused step runs it (``enabled`` 0: none; the other fields are then unread).

    contact: the SelfContact constants; table: the spatial hash as of the lists' build (for a
    particle whose lists overflowed); lists: the NeighbourLists; dx, dv, count: the pass's
    per-particle sums, zero between passes (``apply_contact`` clears them).
    """

    enabled: int
    contact: SelfContact
    table: SpatialHash
    lists: NeighbourLists
    dx: wp.array(dtype=wp.vec3)
    dv: wp.array(dtype=wp.vec3)
    count: wp.array(dtype=float)


@wp.struct
class FusedColliders:
    """The scene's colliders as the fused step runs them (``enabled`` 0: none; the other fields are then unread).

    moving: 1 if some collider moves (its pose is advanced each step, as ``advance_collider_poses``);
    count: colliders in all worlds; linear_velocity, angular_velocity: Control's twists this frame.
    """

    enabled: int
    moving: int
    count: int
    colliders: Colliders
    linear_velocity: wp.array(dtype=wp.vec3)
    angular_velocity: wp.array(dtype=wp.vec3)


@wp.func
def euler_pass(
    springs: LatticeSprings,
    particles: ParticleModel,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    control: ControlInputs,
    dt: float,
    use_old_velocity: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The lattice's serial Euler pass (``integrate_euler_serial_lattice``)."""
    euler_serial_lattice_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator,
                              x_out, v_out)


@wp.func
def euler_pass(  # noqa: F811 (a Warp overload, by spring struct)
    springs: PackedCsrSprings,
    particles: ParticleModel,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    control: ControlInputs,
    dt: float,
    use_old_velocity: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The serial Euler pass over packed forward rows (``integrate_euler_serial``)."""
    euler_serial_rows_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator, x_out,
                           v_out)


@wp.func
def euler_pass(  # noqa: F811 (a Warp overload, by spring struct)
    springs: CsrSprings,
    particles: ParticleModel,
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    control: ControlInputs,
    dt: float,
    use_old_velocity: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
):
    """The serial Euler pass over forward CSR rows (``integrate_euler_serial``)."""
    euler_serial_rows_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator, x_out,
                           v_out)


@wp.func
def fused_step(
    springs: Any,
    particles: ParticleModel,
    limit_indices: wp.array(dtype=wp.vec2i),
    limit_rest_length: wp.array(dtype=float),
    self_contact: FusedContact,
    obstacles: FusedColliders,
    control: ControlInputs,
    dt: float,
    inv_dt: float,
    use_old_velocity: int,
    max_stretch: float,
    limit_count: int,
    limit_iterations: int,
    force_accumulator: wp.array(dtype=wp.vec3),
    x_predicted: wp.array(dtype=wp.vec3),
    x_in: wp.array(dtype=wp.vec3),
    v_in: wp.array(dtype=wp.vec3),
    pose_in: wp.array(dtype=wp.transform),
    x_out: wp.array(dtype=wp.vec3),
    v_out: wp.array(dtype=wp.vec3),
    pose_out: wp.array(dtype=wp.transform),
    resume: int,
):
    """One step from (x_in, v_in) into (x_out, v_out): 1 if it stopped before self-contact (to rebuild), else 0.

    resume 1: the step that stopped, after the host rebuilt the lists: (x_out, v_out) hold its passes 1 and 2
    and the check has run, so it goes on from the listed contact.
    """
    if resume == 0:
        euler_pass(springs, particles, x_in, v_in, control, dt, use_old_velocity, force_accumulator, x_out, v_out)
        if limit_count > 0:
            limit_strain_pass(limit_indices, limit_rest_length, particles, control.inv_mass, max_stretch,
                              limit_count, limit_iterations, inv_dt, x_predicted, x_out, v_out)
    if self_contact.enabled != 0:
        lists = self_contact.lists
        count = x_out.shape[0]
        i = int(0)
        while i < count and resume == 0:
            check_particle(x_out, lists, i)
            i += 1
        if resume == 0:
            close_check(lists)
        if lists.rebuild[0] != 0 and resume == 0:
            return 1
        i = int(0)
        while i < count:
            listed_contact(self_contact.contact, x_out, v_out, control.inv_mass, self_contact.table, dt, lists,
                           self_contact.dx, self_contact.dv, self_contact.count, i)
            i += 1
        i = int(0)
        while i < count:
            apply_contact(self_contact.dx, self_contact.dv, self_contact.count, x_out, v_out, i)
            i += 1
    if obstacles.enabled != 0:
        c = int(0)
        while c < obstacles.count and obstacles.moving != 0:
            advance_pose(pose_in, obstacles.linear_velocity, obstacles.angular_velocity, dt, pose_out, c)
            c += 1
        p = int(0)
        while p < x_out.shape[0]:
            collide_particle(particles, obstacles.colliders, pose_out, control, obstacles.linear_velocity,
                             obstacles.angular_velocity, dt, x_out, v_out, p)
            p += 1
    return 0


@wp.kernel
def fused_euler_steps(
    # Model:
    springs: Any,
    particles: ParticleModel,
    limit_indices: wp.array(dtype=wp.vec2i),
    limit_rest_length: wp.array(dtype=float),
    # Control: (and the colliders' twists, in obstacles)
    control: ControlInputs,
    obstacles: FusedColliders,
    # In:
    dt: float,
    inv_dt: float,
    use_old_velocity: int,
    max_stretch: float,
    limit_count: int,  # 0: no strain limiting
    limit_iterations: int,
    requested: wp.array(dtype=int),  # [2]: steps to run; 1 if the first resumes a stopped step (see fused_step)
    # Scratch: the serial passes' (force_accumulator zero on entry and exit), self-contact's
    force_accumulator: wp.array(dtype=wp.vec3),
    x_predicted: wp.array(dtype=wp.vec3),
    self_contact: FusedContact,
    # State out: both buffers (collider poses: None without colliders); step 1 reads a and writes b, then back
    x_a: wp.array(dtype=wp.vec3),
    v_a: wp.array(dtype=wp.vec3),
    pose_a: wp.array(dtype=wp.transform),
    x_b: wp.array(dtype=wp.vec3),
    v_b: wp.array(dtype=wp.vec3),
    pose_b: wp.array(dtype=wp.transform),
    # Out:
    progress: wp.array(dtype=int),  # [2]: steps begun; 1 if the last stopped before self-contact, else 0
):
    """``requested[0]`` steps in one thread (launch dim 1), stopping early where the lists must be rebuilt."""
    steps = requested[0]
    resume = requested[1]
    done = int(0)
    stopped = int(0)
    while done < steps:
        stopped = fused_step(springs, particles, limit_indices, limit_rest_length, self_contact, obstacles, control, dt,
                             inv_dt, use_old_velocity, max_stretch, limit_count, limit_iterations, force_accumulator,
                             x_predicted, x_a, v_a, pose_a, x_b, v_b, pose_b, resume)
        resume = 0
        done += 1
        if stopped != 0 or done == steps:
            break
        stopped = fused_step(springs, particles, limit_indices, limit_rest_length, self_contact, obstacles, control, dt,
                             inv_dt, use_old_velocity, max_stretch, limit_count, limit_iterations, force_accumulator,
                             x_predicted, x_b, v_b, pose_b, x_a, v_a, pose_a, 0)
        done += 1
        if stopped != 0:
            break
    progress[0] = done
    progress[1] = stopped


for _springs in (LatticeSprings, PackedCsrSprings, CsrSprings):
    wp.overload(fused_euler_steps, {"springs": _springs})


def launch_fused_steps(springs, particles: ParticleModel, limit_indices: wp.array, limit_rest_length: wp.array,
                       control: ControlInputs, obstacles: FusedColliders, dt: float, use_old_velocity: int,
                       max_stretch: float, limit_count: int, limit_iterations: int, requested: wp.array,
                       force_accumulator: wp.array, x_predicted: wp.array, self_contact: FusedContact, state_a,
                       state_b, progress: wp.array, *, record: bool = False):
    """Launch ``fused_euler_steps`` (dim 1); with ``record``, return the recorded launch (a zero-argument callable).

    springs: ``LatticeSprings`` or the forward rows (``PackedCsrSprings`` or ``CsrSprings``). dt [s]:
    the step; 1/dt is computed here as the unfused strain limiter computes it. requested: int [2]
    (steps, and 1 if the first resumes the step that stopped), read at each launch; progress: int [2],
    written. state_a, state_b: the two States (``x``, ``v``: [particle_count] vec3, m and m/s;
    ``collider_pose``: [collider_count] transforms or None).
    """
    inputs = [springs, particles, limit_indices, limit_rest_length, control, obstacles, dt, 1.0 / dt,
              use_old_velocity, max_stretch, limit_count, limit_iterations, requested, force_accumulator,
              x_predicted, self_contact]
    outputs = [state_a.x, state_a.v, state_a.collider_pose, state_b.x, state_b.v, state_b.collider_pose, progress]
    return launch(fused_euler_steps, 1, inputs, outputs, state_a.x.device, record)
