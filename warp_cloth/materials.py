"""Cloth materials: areal density, spring coefficients per spring type, air damping, thickness."""

from dataclasses import dataclass, fields

from ._validate import positive_float

__all__ = ["COTTON", "DENIM", "LATTICE_SPRING_TYPES", "PRESETS", "SEED_TABLE_I", "SILK", "SPRING_TYPES"]


@dataclass(frozen=True)
class Material:
    """A cloth material for the mass-spring lattice.

    Spring coefficients are per spring, as the seed paper states them (a mass-spring model has no
    unique map from continuum moduli; see the presets for how each was chosen).

    Attributes:
        density: areal density [kg m^-2]; particle masses follow from it by lattice area.
        k_structural, k_shear, k_bending: spring stiffness [kg s^-2 = N m^-1].
        d_structural, d_shear, d_bending: spring damping [kg s^-1 = N s m^-1].
        air_damping: drag per unit area [kg m^-2 s^-1]; force = air_damping * area * (wind - v).
        thickness: cloth thickness [m]; particles rest thickness/2 above a table.
    """

    density: float
    k_structural: float
    k_shear: float
    k_bending: float
    d_structural: float
    d_shear: float
    d_bending: float
    air_damping: float = 0.0
    thickness: float = 0.002

    def __post_init__(self):
        for field in fields(self):
            allow_zero = field.name not in ("density", "thickness")
            object.__setattr__(
                self, field.name, positive_float(f"Material.{field.name}", getattr(self, field.name),
                                                 allow_zero=allow_zero)
            )

    def stiffness(self, spring_type: str) -> float:
        """Stiffness [N/m] of a spring type; stitches (seams joining two layers) use the structural one."""
        return getattr(self, f"k_{_COEFFICIENTS_OF[spring_type]}")

    def damping(self, spring_type: str) -> float:
        """Damping [N s/m] of a spring type; stitches use the structural one."""
        return getattr(self, f"d_{_COEFFICIENTS_OF[spring_type]}")


# The lattice's three spring types, plus stitches that sew two garment layers together.
LATTICE_SPRING_TYPES = ("structural", "shear", "bending")
SPRING_TYPES = (*LATTICE_SPRING_TYPES, "stitch")
_COEFFICIENTS_OF = {"structural": "structural", "shear": "shear", "bending": "bending", "stitch": "structural"}

# The seed paper's Table I. Its springs are per spring, independent of spacing. The paper gives no
# mass; we choose 0.2 kg m^-2 (a light cotton cloth, 200 g m^-2), so its 10 x 5 cloth at 80 mm
# (0.72 m x 0.32 m) weighs 46 g. Air damping and thickness are ours too (the paper gives none):
# air drag on cloth, 0.5 rho_air C_d v^2 with C_d ~ 1, linearised at v ~ 0.5 m/s, is ~0.3 kg m^-2 s^-1,
# which lets the hung cloth settle in a few seconds instead of swinging for minutes.
SEED_TABLE_I = Material(
    density=0.2,
    k_structural=0.3,
    k_shear=0.03,
    k_bending=0.003,
    d_structural=0.01,
    d_shear=0.001,
    d_bending=0.0001,
    air_damping=0.3,
    thickness=0.002,
)

# Woven cotton (plain weave, about 150 g m^-2, 0.3 mm thick). For a square lattice of structural
# springs, a spring's stiffness equals the sheet's 2D tensile stiffness [N/m] whatever the spacing.
# Kawabata KES-F tensile tests of cotton shirting give roughly 1 % strain at 10 N per metre of
# width in the low-load region (Kawabata and Niwa 1989, "Fabric performance in clothing and clothing
# manufacture", J. Textile Institute 80(1)); that is ~1e3 N/m. Shear rigidity is far lower
# (KES G of ~1 gf/cm/deg, i.e. ~60 N/m per radian), and bending is weak (B ~ 0.01 gf cm^2/cm);
# the shear and bending springs below are scaled to those ratios. Damping gives each spring a
# damping ratio near 0.05 at 1 cm spacing. These are order-of-magnitude values: fit them to your
# own cloth (the vision issue adds material fitting).
COTTON = Material(
    density=0.15,
    k_structural=1000.0,
    k_shear=60.0,
    k_bending=1.0,
    d_structural=0.02,
    d_shear=0.002,
    d_bending=0.0002,
    air_damping=0.05,
    thickness=0.0003,
)

# Denim (3/1 twill, 12-14 oz/yd^2, so about 0.42 kg m^-2, 0.8 mm thick). KES-F tensile data put
# denim's low-load tensile stiffness at roughly three times a cotton shirting's, its bending
# rigidity at roughly ten times (Kawabata and Niwa 1989; Hu, "Structure and mechanics of woven
# fabrics", Woodhead 2004, ch. 4). Order-of-magnitude values: fit them to your own cloth.
DENIM = Material(
    density=0.42,
    k_structural=3000.0,
    k_shear=200.0,
    k_bending=10.0,
    d_structural=0.05,
    d_shear=0.005,
    d_bending=0.0005,
    air_damping=0.05,
    thickness=0.0008,
)

# Silk (charmeuse, 16-19 momme, so about 0.07 kg m^-2, 0.1 mm thick): about a third of cotton's
# tensile stiffness, very low shear and bending rigidity (same sources). Light, so air drag matters.
SILK = Material(
    density=0.07,
    k_structural=300.0,
    k_shear=10.0,
    k_bending=0.05,
    d_structural=0.005,
    d_shear=0.0005,
    d_bending=0.00005,
    air_damping=0.05,
    thickness=0.0001,
)

PRESETS = {"seed_table_i": SEED_TABLE_I, "cotton": COTTON, "denim": DENIM, "silk": SILK}
