"""Contact with the ground / table plane: projection plus Coulomb friction on the velocity."""

import warp as wp


@wp.func
def resolve_ground_contact(
    x: wp.vec3,
    v: wp.vec3,
    ground_height: float,
    contact_radius: float,
    friction: float,
):
    """Push a particle out of the plane ``z = ground_height`` and apply friction.

    Returns the corrected position [m] and velocity [m/s]. The normal velocity into the plane
    is removed; the tangential speed drops by ``friction`` times that normal change and stops
    (static friction) when it would reverse.
    """
    floor = ground_height + contact_radius
    if x[2] >= floor:
        return x, v
    x_out = wp.vec3(x[0], x[1], floor)
    normal_speed = v[2]
    v_out = v
    if normal_speed < 0.0:
        tangential = wp.vec3(v[0], v[1], 0.0)
        tangential_speed = wp.length(tangential)
        speed_loss = -friction * normal_speed
        if tangential_speed <= speed_loss:
            v_out = wp.vec3(0.0)
        else:
            v_out = tangential * (1.0 - speed_loss / tangential_speed)
    return x_out, v_out
