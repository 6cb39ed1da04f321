"""The cloth: particles, springs by type, faces and material, built on the host with numpy."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._memory import check_cloth_fits
from ._validate import (
    _numeric_array,
    check_choice,
    check_identifier,
    check_int,
    finite_points,
    finite_vector,
    positive_float,
)
from .errors import ConfigurationError
from .materials import LATTICE_SPRING_TYPES, SEED_TABLE_I, SPRING_TYPES, Material

__all__ = ["Cloth", "Lattice", "lattice_springs"]

# In-plane axes (i direction, j direction) for each lattice plane. For "xz" rows go down (-z) from
# the origin, so the lattice hangs from its first row like a curtain from a rod.
_PLANE_AXES = {
    "xy": ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "xz": ((1.0, 0.0, 0.0), (0.0, 0.0, -1.0)),
    "yz": ((0.0, 1.0, 0.0), (0.0, 0.0, -1.0)),
}


@dataclass(frozen=True)
class Lattice:
    """A regular lattice description, kept so solvers can find neighbours by index arithmetic."""

    nx: int
    ny: int
    spacing_i: float
    spacing_j: float

    def describes(self, cloth: Cloth) -> bool:
        """True if the cloth still has exactly this lattice's springs (the user may have edited them)."""
        if cloth.particle_count != self.nx * self.ny:
            return False
        expected = lattice_springs(self.nx, self.ny)
        return len(cloth.springs["stitch"]) == 0 and all(
            np.array_equal(cloth.springs[t], expected[t]) for t in LATTICE_SPRING_TYPES
        )


def lattice_springs(nx: int, ny: int) -> dict:
    """Structural, shear and bending springs of an nx x ny lattice, particle (i, j) = j * nx + i."""
    index = np.arange(nx * ny).reshape(ny, nx)

    def pairs(a, b):
        return np.stack([a.reshape(-1), b.reshape(-1)], axis=1).astype(np.int32)

    return {
        "structural": np.concatenate([pairs(index[:, :-1], index[:, 1:]), pairs(index[:-1, :], index[1:, :])]),
        "shear": np.concatenate([pairs(index[:-1, :-1], index[1:, 1:]), pairs(index[:-1, 1:], index[1:, :-1])]),
        "bending": np.concatenate([pairs(index[:, :-2], index[:, 2:]), pairs(index[:-2, :], index[2:, :])]),
    }


class Cloth:
    """Particles joined by structural, shear and bending springs.

    Args:
        positions: rest (and initial) particle positions [m], shape (n, 3).
        springs: spring type ("structural", "shear", "bending") -> (m, 2) particle indices.
        material: the Material giving density and per-type spring coefficients.
        masses: particle masses [kg], shape (n,); default: ``material.density * areas``.
        areas: area each particle stands for [m^2], shape (n,) (air drag, mass); default:
            ``masses / material.density`` or, with neither given, the total face area spread
            over face corners.
        faces: quads (f, 4) or triangles (f, 3) of particle indices, for export.
        name: used for the USD prim.
    """

    def __init__(
        self,
        positions,
        *,
        springs: dict,
        material: Material = SEED_TABLE_I,
        masses=None,
        areas=None,
        faces=None,
        name: str = "cloth",
        lattice: Lattice | None = None,
        points: dict | None = None,
    ):
        self.material = material
        self.positions = finite_points("positions", positions)
        # Rest lengths come from the float64 input, so a lattice far from the origin keeps exact spacing.
        self._rest_positions = np.asarray(positions, dtype=np.float64)
        n = self.positions.shape[0]
        if n < 2:
            raise ConfigurationError(f"positions must hold at least 2 particles, got {n}")
        self.faces = self._check_faces(faces, n)
        self.springs = self._check_springs(springs, n)
        self.areas, self.masses = self._particle_areas_and_masses(areas, masses, n)
        self.name = check_identifier("name", name)
        self.lattice = lattice
        self.points = self._check_points(points or {}, n)
        """Named particles (a garment's shoulders, a towel's corners): name -> particle index."""

    @property
    def material(self) -> Material:
        """The Material: density [kg m^-2], spring coefficients per type, thickness [m], air damping.

        Setting another keeps the masses following the density: masses built from it become
        ``new.density * areas`` (as a cloth built with the new material has them), and masses given
        explicitly are scaled by ``new.density / old.density``. Before, a new density changed nothing."""
        return self._material

    @material.setter
    def material(self, material: Material) -> None:
        if not isinstance(material, Material):
            raise ConfigurationError(f"material must be a warp_cloth.Material, got {type(material).__name__}")
        old = getattr(self, "_material", None)
        self._material = material
        if old is None or not hasattr(self, "masses") or material.density == old.density:
            return
        if self._mass_source is None:  # masses were density * areas
            self.masses = (material.density * self._mass_areas).astype(np.float32)
        else:
            self._mass_source = self._mass_source * (material.density / old.density)
            self.masses = self._mass_source.astype(np.float32)

    # --- construction -------------------------------------------------------------------------
    @classmethod
    def grid(
        cls,
        nx: int,
        ny: int,
        spacing,
        *,
        material: Material = SEED_TABLE_I,
        origin=(0.0, 0.0, 0.0),
        plane: str = "xy",
        particle_mass: float | None = None,
        name: str = "cloth",
    ) -> Cloth:
        """A quadrangular lattice of nx x ny particles; particle (i, j) has index ``j * nx + i``.

        ``spacing`` [m] is one number or (along i, along j). ``plane`` is "xy" (lying flat, i along
        +x, j along +y), "xz" (hanging: i along +x, j along -z) or "yz". Masses come from
        ``material.density`` times each particle's lattice area (a corner gets a quarter cell, an
        edge half, an inner particle one), unless ``particle_mass`` [kg] gives every particle the
        same mass. The corners are named points: ``bottom_left`` is particle 0 lying flat ("xy"),
        ``top_left`` when hanging ("xz", "yz", where rows go down); ``*_right`` ends the row.
        """
        nx, ny = check_int("nx", nx, low=2), check_int("ny", ny, low=2)  # a lattice needs two rows
        if np.ndim(spacing) == 0:
            spacing_i = spacing_j = positive_float("spacing", spacing)
        else:
            pair = np.asarray(spacing).reshape(-1)
            if pair.size != 2:
                raise ConfigurationError(f"spacing must be one number or two, got {spacing!r}")
            spacing_i = positive_float("spacing[0]", pair[0])
            spacing_j = positive_float("spacing[1]", pair[1])
        plane = check_choice("plane", plane, sorted(_PLANE_AXES))
        origin = np.asarray(finite_vector("origin", origin))
        if not isinstance(material, Material):
            raise ConfigurationError(f"material must be a warp_cloth.Material, got {type(material).__name__}")
        check_identifier("name", name)
        particle_mass = None if particle_mass is None else positive_float("particle_mass", particle_mass)
        check_cloth_fits(f"Cloth.grid(nx={nx}, ny={ny})", nx * ny)  # before the first array is allocated
        axis_i, axis_j = (np.asarray(a) for a in _PLANE_AXES[plane])

        jj, ii = np.mgrid[0:ny, 0:nx]
        positions = (
            origin[None, :]
            + (ii.reshape(-1, 1) * spacing_i) * axis_i[None, :]
            + (jj.reshape(-1, 1) * spacing_j) * axis_j[None, :]
        )
        index = np.arange(nx * ny).reshape(ny, nx)
        springs = lattice_springs(nx, ny)
        faces = np.stack(
            [index[:-1, :-1].reshape(-1), index[:-1, 1:].reshape(-1), index[1:, 1:].reshape(-1),
             index[1:, :-1].reshape(-1)], axis=1,
        )
        weight_i = np.where((ii == 0) | (ii == nx - 1), 0.5, 1.0)
        weight_j = np.where((jj == 0) | (jj == ny - 1), 0.5, 1.0)
        areas = (weight_i * weight_j).reshape(-1) * spacing_i * spacing_j
        masses = None
        if particle_mass is not None:
            masses = np.full(nx * ny, particle_mass)
        first, last = ("bottom", "top") if plane == "xy" else ("top", "bottom")  # "xz"/"yz" rows go down
        corners = {f"{first}_left": 0, f"{first}_right": nx - 1, f"{last}_left": (ny - 1) * nx,
                   f"{last}_right": ny * nx - 1}
        return cls(
            positions, springs=springs, material=material, masses=masses, areas=areas, faces=faces,
            name=name, lattice=Lattice(nx, ny, spacing_i, spacing_j), points=corners,
        )

    @classmethod
    def from_mesh(cls, source, *, material: Material | None = None, name: str = "mesh", quads: bool = True) -> Cloth:
        """A cloth from a mesh file (OBJ, PLY, STL, GLB, OFF) or a ``trimesh.Trimesh``.

        See ``warp_cloth.meshes.cloth_from_mesh``; the material defaults to cotton.
        """
        from .materials import COTTON
        from .meshes import cloth_from_mesh

        return cloth_from_mesh(source, material=material or COTTON, name=name, quads=quads)

    # --- derived quantities -------------------------------------------------------------------
    @property
    def rest_positions(self) -> np.ndarray:
        """Rest particle positions [m], float64, shape (n, 3) (a read-only view)."""
        view = self._rest_positions.view()
        view.flags.writeable = False
        return view

    @property
    def particle_count(self) -> int:
        return int(self.positions.shape[0])

    @property
    def spring_count(self) -> int:
        return int(sum(len(s) for s in self.springs.values()))

    @property
    def total_mass(self) -> float:
        """Cloth mass [kg]."""
        return float(self.masses.sum())

    def rest_lengths(self, spring_type: str) -> np.ndarray:
        """Rest lengths [m] of one spring type, from the rest positions, shape (m,)."""
        pairs = self.springs[spring_type]
        x = self._rest_positions
        return np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1).astype(np.float32)

    def strain(self, positions, spring_types=("structural", "shear")) -> np.ndarray:
        """Strain ``|l| / l0 - 1`` of the springs of the given types at ``positions`` (n, 3).

        Springs of zero rest length have no strain and are left out.
        """
        x = np.asarray(positions, dtype=np.float64)
        out = []
        for spring_type in spring_types:
            pairs = self.springs[spring_type]
            rest = self.rest_lengths(spring_type)
            measurable = rest > 0.0  # strain is undefined for a spring of zero rest length
            if np.any(measurable):
                length = np.linalg.norm(x[pairs[measurable, 1]] - x[pairs[measurable, 0]], axis=1)
                out.append(length / rest[measurable] - 1.0)
        return np.concatenate(out) if out else np.zeros(0)

    # --- checks -------------------------------------------------------------------------------
    @staticmethod
    def _check_springs(springs, n: int) -> dict:
        if not isinstance(springs, dict):
            raise ConfigurationError("springs must be a dict: spring type -> (m, 2) particle indices")
        unknown = set(springs) - set(SPRING_TYPES)
        if unknown:
            raise ConfigurationError(
                f"springs has unknown spring type(s) {sorted(unknown)}; use {list(SPRING_TYPES)}"
            )
        checked = {}
        for spring_type in SPRING_TYPES:
            pairs = np.asarray(springs.get(spring_type, np.zeros((0, 2))))
            pairs = pairs.reshape(-1, 2) if pairs.size else np.zeros((0, 2), dtype=np.int32)
            if pairs.size and not np.issubdtype(pairs.dtype, np.integer):
                raise ConfigurationError(f"springs[{spring_type!r}] must hold integer particle indices")
            pairs = pairs.astype(np.int32)
            if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
                raise ConfigurationError(
                    f"springs[{spring_type!r}] has a particle index out of range 0..{n - 1}"
                )
            if np.any(pairs[:, 0] == pairs[:, 1]):
                raise ConfigurationError(f"springs[{spring_type!r}] joins a particle to itself")
            checked[spring_type] = pairs
        return checked

    @staticmethod
    def _check_points(points: dict, n: int) -> dict:
        checked = {}
        for label, index in points.items():
            if not isinstance(label, str) or isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
                    or not 0 <= index < n:
                raise ConfigurationError(
                    f"points must map names to particle indices 0..{n - 1}, got {label!r}: {index!r}"
                )
            checked[label] = int(index)
        return checked

    def indices(self, particles, name: str = "particles") -> np.ndarray:
        """Particle indices from indices and/or point names (``["left_shoulder", 3]``), shape (k,).

        Indices must be integers (a float or a bool is refused, not truncated) in 0..n-1; ``name`` is
        the argument's name in the error.
        """
        if isinstance(particles, (str, int, np.integer, float, np.floating, bool, np.bool_)) or particles is None:
            items = [particles]
        else:
            try:
                items = list(np.asarray(particles, dtype=object).reshape(-1))
            except (TypeError, ValueError):
                raise ConfigurationError(f"{name} must be particle indices and/or point names, got {particles!r}") \
                    from None
        out = []
        n = self.particle_count
        for item in items:
            if isinstance(item, str):
                if item not in self.points:
                    known = ", ".join(sorted(self.points)) or "none"
                    raise ConfigurationError(f"{name}: no point named {item!r} on cloth {self.name!r} "
                                             f"(named points: {known})")
                out.append(self.points[item])
            elif isinstance(item, (int, np.integer)) and not isinstance(item, (bool, np.bool_)):
                if not 0 <= item < n:
                    raise ConfigurationError(f"{name} has index {int(item)} out of range: the cloth has {n} "
                                             f"particles (valid indices 0..{n - 1})")
                out.append(int(item))
            else:
                raise ConfigurationError(f"{name} must be integer particle indices or point names, got {item!r} "
                                         f"({type(item).__name__}); a float or a bool is not an index")
        return np.asarray(out, dtype=np.int64) if out else np.zeros(0, dtype=np.int64)

    @staticmethod
    def _check_faces(faces, n: int):
        if faces is None:
            return None
        array = np.asarray(faces)
        if array.ndim != 2 or array.shape[1] not in (3, 4) or not np.issubdtype(array.dtype, np.integer):
            raise ConfigurationError(f"faces must be an integer (f, 3) or (f, 4) array, got shape {array.shape}")
        if array.size and (array.min() < 0 or array.max() >= n):
            raise ConfigurationError(f"faces has a particle index out of range 0..{n - 1}")
        return array.astype(np.int32)

    def _particle_areas_and_masses(self, areas, masses, n: int):
        density = self.material.density
        if masses is not None:
            masses = _numeric_array("masses", masses, "one number per particle").reshape(-1)
            if masses.shape != (n,):
                raise ConfigurationError(f"masses must have one value per particle ({n}), got {masses.shape}")
            if not np.all(np.isfinite(masses)) or np.any(masses <= 0.0):
                bad = int(np.argmax(~np.isfinite(masses) | (masses <= 0.0)))
                raise ConfigurationError(
                    f"masses must be finite and > 0 (pin a particle with Scene.pin instead); "
                    f"particle {bad} has {masses[bad]}"
                )
        if areas is not None:
            areas = _numeric_array("areas", areas, "one number per particle").reshape(-1)
            if areas.shape != (n,) or not np.all(np.isfinite(areas)) or np.any(areas < 0.0):
                raise ConfigurationError(f"areas must be {n} finite values >= 0")
        elif masses is not None:
            areas = masses / density
        else:
            areas = self._face_areas(n)
        self._mass_source = None if masses is None else np.asarray(masses, dtype=np.float64)
        self._mass_areas = areas  # as given or derived, before float32: a new density's masses use it
        if masses is None:
            masses = density * areas
            if np.any(masses <= 0.0):
                raise ConfigurationError(
                    "some particles get no mass (they belong to no face); pass masses= explicitly"
                )
        return areas.astype(np.float32), masses.astype(np.float32)

    def _face_areas(self, n: int) -> np.ndarray:
        areas = np.zeros(n)
        if self.faces is None:
            return areas
        x = self.positions.astype(np.float64)
        corners = self.faces.shape[1]
        for k in range(1, corners - 1):  # fan triangulation
            a, b, c = self.faces[:, 0], self.faces[:, k], self.faces[:, k + 1]
            tri = 0.5 * np.linalg.norm(np.cross(x[b] - x[a], x[c] - x[a]), axis=1)
            for idx in (a, b, c):
                np.add.at(areas, idx, tri / 3.0)
        return areas
