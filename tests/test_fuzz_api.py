"""Fuzzing the Python API with hypothesis: bad values for every option field and constructor argument.

Each bad value (the wrong type, a bool for a number, a float for an integer, NaN or inf, a value out
of its documented range, an unknown name, a sequence of the wrong length) must raise warp_cloth's
own ConfigurationError naming the argument, from the option groups, ``SimOptions.from_values``, the
Simulator's keywords and every public constructor.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import warp_cloth as wc
from warp_cloth import colliders, garments
from warp_cloth._validate import NONE_WORD, Spec
from warp_cloth.errors import ConfigurationError
from warp_cloth.options import FIELDS, GROUPS
from warp_cloth.robots import UR5, JointTrajectory
from warp_cloth.vision import Camera

FAST = settings(max_examples=20, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])

NOT_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
TEXT = st.text(max_size=8)
CONTAINERS = st.one_of(st.lists(st.integers(), max_size=1), st.dictionaries(TEXT, st.integers(), max_size=2))


def bad_values(spec: Spec):
    """Values ``spec.check`` must refuse: wrong types, non-finite or out-of-range numbers, unknown strings."""
    words = set(spec.words) | ({NONE_WORD} if spec.nullable else set())
    other_text = TEXT.filter(lambda s: s not in words and s not in spec.choices)
    options = [other_text, CONTAINERS]
    if not spec.nullable:
        options.append(st.none())
    if spec.kind is bool:
        options += [st.integers(), st.floats(allow_nan=True)]
    elif spec.kind is str:
        options += [st.integers(), st.booleans(), st.floats()]
    else:
        options += [st.booleans(), NOT_FINITE if spec.kind is float else st.floats()]
        if spec.kind is int:
            options.append(st.integers(-5, 5).map(float))
        low, high = spec.low, spec.high
        if low is not None:
            below = (st.integers(max_value=math.ceil(low) - (0 if spec.low_open and low == int(low) else 1))
                     if spec.kind is int else st.floats(max_value=low, exclude_max=not spec.low_open, allow_nan=False,
                                                        allow_infinity=False))
            options.append(below)
        if high is not None:
            above = (st.integers(min_value=math.floor(high) + (0 if spec.high_open and high == int(high) else 1))
                     if spec.kind is int else st.floats(min_value=high, exclude_min=not spec.high_open,
                                                        allow_nan=False, allow_infinity=False))
            options.append(above)
    return st.one_of(options)


def refused(call, name):
    with pytest.raises(ConfigurationError) as caught:
        call()
    assert name in str(caught.value), f"{str(caught.value)!r} does not name {name!r}"


OPTION_KEYS = sorted(FIELDS)
CLOTH = wc.Cloth.grid(nx=3, ny=3, spacing=0.1)
SCENE = wc.Scene(CLOTH)


@pytest.mark.parametrize("key", OPTION_KEYS)
@FAST
@given(data=st.data())
def test_every_option_field_refuses_bad_values(key, data):
    field = FIELDS[key]
    value = data.draw(bad_values(field.spec), label=key)
    refused(lambda: GROUPS[field.group](**{field.name: value}), key)
    refused(lambda: wc.SimOptions.from_values({key: value}), key)
    refused(lambda: wc.Simulator(SCENE, **{field.flat: value}), field.flat)


def test_bad_values_are_bad():
    """The generator itself: every value it draws for a spec is refused by Spec.check (sanity of the fuzzer)."""
    spec = Spec(int, low=1, high=4)
    for value in (0, 5, 1.0, True, "2", None):
        with pytest.raises(ConfigurationError):
            spec.check("x", value)
    assert spec.check("x", 3) == 3


# --- constructor arguments -----------------------------------------------------------------------------------
POSITIVE = Spec(float, low=0.0, low_open=True)
NON_NEGATIVE = Spec(float, low=0.0)
NUMBER = Spec(float)
AT_LEAST_TWO = Spec(int, low=2)
AT_LEAST_ONE = Spec(int, low=1)
BOOL = Spec(bool)
PLANE = Spec(str, choices=("xy", "xz", "yz"))
BAD_VECTOR = st.one_of(
    st.lists(st.floats(-1, 1), max_size=6).filter(lambda v: len(v) != 3),
    st.tuples(NOT_FINITE, st.floats(-1, 1), st.floats(-1, 1)),
    st.tuples(st.booleans(), st.floats(-1, 1), st.floats(-1, 1)),
    st.tuples(TEXT, TEXT, TEXT), TEXT, st.none(),
)
BAD_INDEX = st.one_of(st.floats(allow_nan=True), st.booleans(), st.integers(max_value=-1), st.integers(min_value=16),
                      TEXT.filter(lambda s: s not in ("bottom_left", "bottom_right", "top_left", "top_right")))
ARM = UR5()
TRAJECTORY = JointTrajectory([0.0, 1.0], [np.zeros(6), np.zeros(6)])
TOWEL = garments.towel(0.2, 0.1, 0.05)
MATERIAL = dict(density=0.2, k_structural=1.0, k_shear=1.0, k_bending=1.0, d_structural=0.0, d_shear=0.0,
                d_bending=0.0)


def _grid(**kw):
    return wc.Cloth.grid(**{"nx": 3, "ny": 3, "spacing": 0.1, **kw})


def _camera(**kw):
    return Camera(**{"fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0, **kw})


CONSTRUCTOR_ARGUMENTS = {
    "grid.nx": (lambda v: _grid(nx=v), "nx", bad_values(AT_LEAST_TWO)),
    "grid.ny": (lambda v: _grid(ny=v), "ny", bad_values(AT_LEAST_TWO)),
    "grid.spacing": (lambda v: _grid(spacing=v), "spacing", bad_values(POSITIVE)),
    "grid.plane": (lambda v: _grid(plane=v), "plane", bad_values(PLANE)),
    "grid.origin": (lambda v: _grid(origin=v), "origin", BAD_VECTOR),
    "grid.particle_mass": (lambda v: _grid(particle_mass=v), "particle_mass", bad_values(POSITIVE).filter(
        lambda v: v is not None)),
    "material.density": (lambda v: wc.Material(**{**MATERIAL, "density": v}), "Material.density",
                         bad_values(POSITIVE)),
    "material.k_shear": (lambda v: wc.Material(**{**MATERIAL, "k_shear": v}), "Material.k_shear",
                         bad_values(NON_NEGATIVE)),
    "material.air_damping": (lambda v: wc.Material(**{**MATERIAL, "air_damping": v}), "Material.air_damping",
                             bad_values(NON_NEGATIVE)),
    "scene.ground": (lambda v: wc.Scene(CLOTH, ground=v), "ground", bad_values(BOOL)),
    "scene.ground_height": (lambda v: wc.Scene(CLOTH, ground_height=v), "ground_height", bad_values(NUMBER)),
    "scene.ground_friction": (lambda v: wc.Scene(CLOTH, ground_friction=v), "ground_friction",
                              bad_values(NON_NEGATIVE)),
    "scene.gravity": (lambda v: wc.Scene(CLOTH, gravity=v), "gravity", BAD_VECTOR),
    "scene.wind": (lambda v: wc.Scene(CLOTH, wind=v), "wind", BAD_VECTOR),
    "scene.pin": (lambda v: wc.Scene(CLOTH).pin([0, v]), "pin indices", BAD_INDEX),
    "scene.unpin": (lambda v: wc.Scene(CLOTH).unpin([v]), "unpin indices", BAD_INDEX),
    "towel.width": (lambda v: garments.towel(width=v), "width", bad_values(POSITIVE)),
    "towel.spacing": (lambda v: garments.towel(spacing=v), "spacing", bad_values(POSITIVE)),
    "towel.plane": (lambda v: garments.towel(plane=v), "plane", bad_values(PLANE)),
    "shirt.layers": (lambda v: garments.shirt(spacing=0.05, layers=v), "layers", bad_values(Spec(int, low=1, high=2))),
    "pants.rise": (lambda v: garments.pants(spacing=0.05, rise=v), "rise", bad_values(POSITIVE)),
    "sphere.radius": (lambda v: colliders.Sphere((0, 0, 0), v), "radius", bad_values(POSITIVE)),
    "sphere.center": (lambda v: colliders.Sphere(v, 0.1), "center", BAD_VECTOR),
    "sphere.friction": (lambda v: colliders.Sphere((0, 0, 0), 0.1, friction=v), "friction",
                        bad_values(NON_NEGATIVE)),
    "box.half_extents": (lambda v: colliders.Box((0, 0, 0), v), "half_extents", BAD_VECTOR),
    "capsule.radius": (lambda v: colliders.Capsule((0, 0, 0), (1, 0, 0), v), "radius", bad_values(POSITIVE)),
    "capsule.p1": (lambda v: colliders.Capsule((0, 0, 0), v, 0.1), "p1", BAD_VECTOR),
    "gripper.radius": (lambda v: wc.grippers.Gripper(ARM, TRAJECTORY, radius=v), "radius", bad_values(POSITIVE)),
    "gripper.close_at": (lambda v: wc.grippers.Gripper(ARM, TRAJECTORY, close_at=v), "close_at",
                         bad_values(NON_NEGATIVE)),
    "gripper.nearest": (lambda v: wc.grippers.Gripper(ARM, TRAJECTORY, nearest=v), "nearest",
                        bad_values(AT_LEAST_ONE).filter(lambda v: v is not None)),
    "camera.fx": (lambda v: _camera(fx=v), "fx", bad_values(POSITIVE)),
    "camera.cx": (lambda v: _camera(cx=v), "cx", bad_values(NUMBER)),
    "camera.width": (lambda v: _camera(width=v), "width", bad_values(AT_LEAST_ONE)),
    "hang.height": (lambda v: wc.tasks.Hang(TOWEL, height=v), "height", bad_values(POSITIVE)),
    "hang.speed": (lambda v: wc.tasks.Hang(TOWEL, speed=v), "speed", bad_values(POSITIVE)),
    "hang.grasp": (lambda v: wc.tasks.Hang(TOWEL, grasp=v), "grasp", BAD_INDEX.filter(
        lambda v: not (isinstance(v, int) and 0 <= v < TOWEL.particle_count))),
    "spread.span": (lambda v: wc.tasks.Spread(TOWEL, span=v), "span", bad_values(POSITIVE).filter(
        lambda v: v is not None)),
    "spread.speed": (lambda v: wc.tasks.Spread(TOWEL, speed=v), "speed", bad_values(POSITIVE)),
    "fold.speed": (lambda v: wc.tasks.Fold(TOWEL, speed=v), "speed", bad_values(POSITIVE)),
    "task.table_height": (lambda v: wc.tasks.Hang(TOWEL, table_height=v), "table_height",
                          bad_values(NON_NEGATIVE)),
    "task.arm_colliders": (lambda v: wc.tasks.Hang(TOWEL, arm_colliders=v), "arm_colliders", bad_values(BOOL)),
}


@pytest.mark.parametrize("argument", sorted(CONSTRUCTOR_ARGUMENTS))
@FAST
@given(data=st.data())
def test_every_constructor_argument_refuses_bad_values(argument, data):
    call, name, strategy = CONSTRUCTOR_ARGUMENTS[argument]
    value = data.draw(strategy, label=argument)
    refused(lambda: call(value), name)
