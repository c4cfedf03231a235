"""Scene composition on simple trimesh objects (boxes, cylinders, spheres, boolean unions):
accepted interactions touch the object and barely enter it, checked with trimesh's own
proximity and inside queries (independent of the composer's libigl ones); bad placements are
rejected with their reason; seeds reproduce."""

import os
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
torch = pytest.importorskip("torch")

from hoi_pipeline.data import scene  # noqa: E402

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def body():
    from hoi_pipeline.human.anny_body import get_body

    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    return get_body()


def _centred(mesh):
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    return mesh


def _box(size, at=(0.0, 0.0, 0.0)):
    return trimesh.creation.box(size, trimesh.transformations.translation_matrix(at))


def _union(parts):
    return _centred(trimesh.boolean.union(parts, engine="manifold"))


def chair():
    legs = [_box((0.04, 0.04, 0.45), (x, y, 0.225)) for x in (-0.2, 0.2) for y in (-0.2, 0.2)]
    seat, back = _box((0.45, 0.45, 0.04), (0, 0, 0.45)), _box((0.45, 0.04, 0.45), (0, 0.205, 0.69))
    return _union([seat, back] + legs)


def table():
    legs = [_box((0.05, 0.05, 0.72), (x, y, 0.36)) for x in (-0.45, 0.45) for y in (-0.3, 0.3)]
    return _union([_box((1.0, 0.7, 0.04), (0, 0, 0.73))] + legs)


def monitor():
    return _union([_box((0.55, 0.05, 0.35), (0, 0, 0.3)), _box((0.06, 0.06, 0.14), (0, 0.02, 0.07)),
                   _box((0.25, 0.18, 0.02), (0, 0.02, 0.01))])


def suitcase():
    mesh = _union([_box((0.42, 0.22, 0.6), (0, 0, 0.3)), _box((0.14, 0.03, 0.03), (0, 0, 0.615))])
    return mesh, {"handle": np.array([0.0, 0.0, mesh.bounds[1, 2]])}


def stool():
    return trimesh.creation.cylinder(radius=0.18, height=0.5, sections=32)


def ball(radius):
    return trimesh.creation.icosphere(subdivisions=3, radius=radius)


def rolled_mat():
    return trimesh.creation.cylinder(
        radius=0.07, height=0.6, sections=24,
        transform=trimesh.transformations.rotation_matrix(np.pi / 2, (0, 1, 0)))


# kind, style, object, contact points, vertex groups that must touch it (any of them for
# one-handed styles), whether it rests on the floor.
CASES = {
    "sit_chair": ("sit", "thighs", chair, None, ["seat"], True),
    "sit_stool": ("sit", None, stool, None, ["seat"], True),
    "carry_box": ("carry", "front", lambda: _box((0.4, 0.3, 0.3)), None, ["left_hand", "right_hand"], False),
    "carry_suitcase": ("carry", "side", suitcase, None, ["left_hand|right_hand"], False),
    "carry_backpack": ("carry", "back", lambda: _box((0.32, 0.18, 0.45)), None, ["torso"], False),
    "push_table": ("push", "two_hands", table, None, ["left_hand", "right_hand"], True),
    "touch_monitor": ("touch", "one_hand", monitor, None, ["left_hand|right_hand"], True),
    "hold_ball": ("hold_ball", "front", lambda: ball(0.3), None, ["left_hand", "right_hand"], False),
    "mat_stand": ("mat", None, lambda: _box((0.6, 1.7, 0.006)), None, ["left_foot", "right_foot"], True),
    "mat_hold": ("mat", None, rolled_mat, None, ["left_hand", "right_hand"], False),
}


def _object(make, contacts):
    made = make()
    return made if isinstance(made, tuple) else (made, contacts)


def _first_accepted(body, mesh, kind, style, contacts, seeds=range(10)):
    for seed in seeds:
        try:
            rng = np.random.default_rng(seed)
            return scene.compose(mesh, kind, rng, contacts=contacts, style=style, body=body)
        except scene.CompositionRejected:
            continue
    pytest.fail(f"no accepted {kind}/{style} composition in {len(seeds)} seeds")


@pytest.mark.parametrize("case", sorted(CASES))
def test_accepted_interactions_touch_and_barely_enter_the_object(body, case):
    kind, style, make, contacts, parts, on_floor = CASES[case]
    mesh, contacts = _object(make, contacts)
    inter = _first_accepted(body, mesh, kind, style, contacts)
    world = mesh.copy()
    world.apply_transform(np.block([[inter.object_rotation, inter.object_translation[:, None]],
                                    [np.zeros((1, 3)), np.ones((1, 1))]]))
    vertices = inter.vertices.astype(np.float64)
    for part in parts:  # "a|b": either part
        distances = [trimesh.proximity.closest_point(world, vertices[body.vertex_groups[name]])[1].min()
                     for name in part.split("|")]
        assert min(distances) <= scene.CONTACT_THRESHOLD, (part, distances)
    near = vertices[np.all((vertices > world.bounds[0]) & (vertices < world.bounds[1]), axis=1)]
    inside = near[world.contains(near)] if len(near) else near
    depth = trimesh.proximity.closest_point(world, inside)[1].max() if len(inside) else 0.0
    assert depth <= scene.PENETRATION_THRESHOLD
    assert np.isclose(depth, inter.penetration, atol=0.003)
    assert vertices[:, 2].min() > -scene.PENETRATION_THRESHOLD  # not through the floor
    if on_floor:
        assert abs(world.bounds[0, 2]) < 1e-6
    else:
        assert world.bounds[0, 2] > 0.0
    R = inter.object_rotation
    np.testing.assert_allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-12)  # upright


def test_the_interaction_reproduces_its_vertices_and_its_seed(body):
    mesh = chair()
    first = _first_accepted(body, mesh, "sit", None, None, seeds=[5])
    again = _first_accepted(body, mesh, "sit", None, None, seeds=[5])
    np.testing.assert_array_equal(first.vertices, again.vertices)
    np.testing.assert_array_equal(first.object_translation, again.object_translation)
    with torch.no_grad():
        out = body(first.body)
    np.testing.assert_allclose(out.vertices[0].numpy(), first.vertices, atol=1e-5)
    other = _first_accepted(body, mesh, "sit", None, None, seeds=[6])
    assert not np.allclose(first.vertices, other.vertices)


def test_a_seat_point_under_the_stool_is_rejected_for_penetration(body):
    mesh = stool()
    bottom = {"seat": np.array([0.0, 0.0, mesh.bounds[0, 2]])}  # sits the body inside it
    with pytest.raises(scene.CompositionRejected) as caught:
        scene.compose(mesh, "sit", np.random.default_rng(0), contacts=bottom, body=body)
    assert caught.value.reason == "penetration"
    assert caught.value.penetration > scene.PENETRATION_THRESHOLD


def test_an_object_too_wide_to_hold_is_rejected(body):
    with pytest.raises(scene.CompositionRejected) as caught:
        scene.compose(_box((2.0, 0.3, 0.3)), "carry", np.random.default_rng(0), style="front", body=body)
    assert caught.value.reason in ("reach", "penetration", "contact")


def test_style_choice_follows_the_contact_points():
    rng = np.random.default_rng(0)
    flat, rolled = np.array([0.6, 1.7, 0.006]), np.array([0.6, 0.14, 0.14])
    assert scene.choose_style("mat", flat, {}, rng) == "stand"
    assert scene.choose_style("mat", rolled, {}, rng) == "hold"
    assert scene.choose_style("carry", rolled, {}, rng) == "front"
    handle = [scene.choose_style("carry", rolled, {"handle": 0}, rng) for _ in range(50)]
    assert set(handle) == {"side", "front"} and handle.count("side") > 25
    straps = {"left_strap": 0, "right_strap": 0, "handle": 0}
    worn = [scene.choose_style("carry", rolled, straps, rng) for _ in range(50)]
    assert worn.count("back") > 25
    assert scene.choose_style("sit", flat, {}, rng) == "thighs"
    with pytest.raises(ValueError):
        scene.choose_style("dance", flat, {}, rng)
