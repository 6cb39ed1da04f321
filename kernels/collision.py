"""The contact kernels, by concern, under their former common name (nothing is defined here).

    colliders.py         rigid obstacles: the Colliders struct, distances, contact, pose advance
    self_contact.py      particle pairs: SelfContact, one pair's share, the pass, the Jacobi apply
    triangle_contact.py  particles against triangles: the test, the reach, the hash and BVH searches
    hashing.py           the spatial hash: its builds and its one query loop
"""

from .colliders import (  # noqa: F401
    COLLIDER_BOX,
    COLLIDER_CAPSULE,
    COLLIDER_MESH,
    COLLIDER_SPHERE,
    Colliders,
    advance_collider_poses,
    collide_with_colliders,
)
from .hashing import SpatialHash, list_hashed_pairs  # noqa: F401
from .self_contact import SelfContact, apply_self_contact, self_contact_particles  # noqa: F401
from .triangle_contact import (  # noqa: F401
    REACH_THREADS,
    self_contact_nearby,
    self_contact_triangles,
    triangle_bounds,
    triangle_reach,
)
