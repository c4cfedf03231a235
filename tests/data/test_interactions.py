"""The interaction mixes of the synthetic data (data/scene.py INTERACTIONS, BEHAVE_MIX): contact
keeps the draws and the dataset key of the generator before the mixes; behave adds nearby,
kick, kneel and lie, each composed and checked with trimesh's own proximity queries (independent
of the composer's libigl ones)."""

import os
from pathlib import Path

import numpy as np
import pytest

trimesh = pytest.importorskip("trimesh")
torch = pytest.importorskip("torch")

from hoi_pipeline.data import scene, synthetic  # noqa: E402
from hoi_pipeline.data.categories import INTERACTION_KINDS  # noqa: E402
from hoi_pipeline.human.anny_body import MAIN_BONES  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
FLAT_MAT = (0.62, 1.75, 0.006)


@pytest.fixture(scope="module")
def body():
    from hoi_pipeline.human.anny_body import get_body

    os.environ.setdefault("ANNY_CACHE_DIR", str(REPO / "cache" / "anny"))
    return get_body()


def _mat():
    return trimesh.creation.box(FLAT_MAT)


def _ball(radius):
    return trimesh.creation.icosphere(subdivisions=3, radius=radius)


def _accepted(body, mesh, kind, style, seeds=range(12), want=3):
    """The first `want` accepted compositions over the seeds."""
    out = []
    for seed in seeds:
        try:
            out.append(scene.compose(mesh, kind, np.random.default_rng(seed), style=style, body=body))
        except scene.CompositionRejected:
            continue
        if len(out) == want:
            return out
    pytest.fail(f"{len(out)} accepted {kind}/{style} compositions in {len(seeds)} seeds, wanted {want}")


def _world(mesh, inter):
    world = mesh.copy()
    world.apply_transform(np.block([[inter.object_rotation, inter.object_translation[:, None]],
                                    [np.zeros((1, 3)), np.ones((1, 1))]]))
    return world


def _distances(world, points):
    return trimesh.proximity.closest_point(world, np.asarray(points, np.float64))[1]


def _min_distance(world, points):
    """Least distance (m) from (N, 3) points to the mesh, exact: the distance to the bounding
    box is a lower bound, so only the points whose box distance is under the least found over
    the 200 nearest to the box need the (slow) exact query."""
    points = np.asarray(points, np.float64)
    box = np.linalg.norm(np.maximum(0.0, np.maximum(world.bounds[0] - points, points - world.bounds[1])), axis=1)
    order = np.argsort(box)
    found = _distances(world, points[order[:200]]).min()
    rest = order[200:][box[order[200:]] < found]
    return min(found, _distances(world, points[rest]).min()) if len(rest) else found


def _joints(body, inter):
    with torch.no_grad():
        out = body(inter.body)
    return dict(zip(MAIN_BONES, out.joints[0].numpy().astype(np.float64)))


def test_contact_draws_what_the_generator_drew_before_the_mixes():
    """interactions='contact' is choose_style alone: the same style and the same generator state
    after it, for every kind (so every later draw of a frame is the same)."""
    objects = {"sit": (0.5, 0.5, 0.9), "carry": (0.4, 0.3, 0.3), "push": (1.0, 0.7, 0.75),
               "touch": (0.55, 0.2, 0.45), "hold_ball": (0.24, 0.24, 0.24), "mat": FLAT_MAT}
    for kind, extents in objects.items():
        for seed in range(5):
            a, b = np.random.default_rng(seed), np.random.default_rng(seed)
            assert scene.choose_interaction(kind, np.array(extents), {}, a, "contact") == \
                (kind, scene.choose_style(kind, np.array(extents), {}, b))
            assert a.random() == b.random()


def test_an_unknown_mix_is_refused_by_the_composer():
    with pytest.raises(ValueError, match="unknown interactions"):
        scene.choose_interaction("carry", np.ones(3), {}, np.random.default_rng(0), "all")


def test_behave_draws_every_style_at_the_shares_of_its_mix():
    """Over 4000 draws per object: the new styles appear at BEHAVE_MIX's shares (within 2.5
    points), the contact styles take the rest, a rolled mat is never knelt or lain on."""
    def shares(kind, extents):
        rng = np.random.default_rng(0)
        drawn = [scene.choose_interaction(kind, np.array(extents), {}, rng, "behave") for _ in range(4000)]
        counts = {}
        for k, s in drawn:
            counts[(k, s)] = counts.get((k, s), 0) + 1
        return {key: n / len(drawn) for key, n in counts.items()}

    def total(found, kind, styles=None):
        return sum(v for (k, s), v in found.items() if k == kind and (styles is None or s in styles))

    ball = shares("hold_ball", (0.24, 0.24, 0.24))
    assert set(ball) == {("nearby", s) for s in scene.STYLES["nearby"]} | \
        {("kick", "left_foot"), ("kick", "right_foot"), ("hold_ball", "front")}
    assert abs(total(ball, "nearby") - 0.15) < 0.025 and abs(total(ball, "kick") - 0.30) < 0.025
    mat = shares("mat", FLAT_MAT)
    assert abs(total(mat, "mat", ("kneel",)) - 0.20) < 0.025
    assert abs(total(mat, "mat", ("lie_back", "lie_front")) - 0.20) < 0.025
    assert abs(total(mat, "mat", ("stand",)) - 0.45) < 0.025
    rolled = shares("mat", (0.62, 0.14, 0.14))
    assert set(rolled) == {("nearby", s) for s in scene.STYLES["nearby"]} | {("mat", "hold")}
    box = shares("carry", (0.4, 0.3, 0.3))
    assert abs(total(box, "nearby") - 0.15) < 0.025 and {k for k, _ in box} == {"nearby", "carry"}


@pytest.mark.parametrize("style", scene.STYLES["nearby"])
def test_nearby_leaves_the_object_on_the_floor_untouched(body, style):
    for make in (lambda: trimesh.creation.box((0.4, 0.3, 0.3)), lambda: _ball(0.12)):
        mesh = make()
        mesh.apply_translation(-mesh.bounds.mean(axis=0))
        for inter in _accepted(body, mesh, "nearby", style, want=2):
            world = _world(mesh, inter)
            gap = _min_distance(world, inter.vertices)
            assert scene.NEARBY_CLEARANCE < gap < scene._NEARBY_GAP[1] + 0.05, gap
            assert abs(world.bounds[0, 2]) < 1e-6  # resting on the floor
            assert inter.vertices[:, 2].min() > -scene.PENETRATION_THRESHOLD
            assert inter.kind == "nearby" and inter.style == style


def test_nearby_too_close_is_rejected_for_clearance(body, monkeypatch):
    monkeypatch.setattr(scene, "_NEARBY_GAP", (0.02, 0.05))
    with pytest.raises(scene.CompositionRejected) as caught:
        scene.compose(trimesh.creation.box((0.4, 0.3, 0.3)), "nearby", np.random.default_rng(0),
                      style="stand", body=body)
    assert caught.value.reason == "clearance"


@pytest.mark.parametrize("radius", [0.12, 0.33])
def test_kick_touches_the_ball_with_one_foot_the_other_planted(body, radius):
    mesh = _ball(radius)
    for style in ("left_foot", "right_foot"):
        for inter in _accepted(body, mesh, "kick", style, want=2):
            world = _world(mesh, inter)
            v = inter.vertices.astype(np.float64)
            kicking, planted = ("left_foot", "right_foot") if style == "left_foot" else ("right_foot", "left_foot")
            assert _distances(world, v[body.vertex_groups[kicking]]).min() <= scene.CONTACT_THRESHOLD
            assert abs(v[body.vertex_groups[planted]][:, 2].min()) < 0.01  # the sole on the floor
            assert abs(world.bounds[0, 2]) < 1e-6  # the ball on the floor
            inside = v[world.contains(v)]
            depth = _distances(world, inside).max() if len(inside) else 0.0
            assert depth <= scene.PENETRATION_THRESHOLD
            assert v[:, 2].min() > -scene.PENETRATION_THRESHOLD


def test_kneeling_puts_the_knees_and_shins_on_the_mat(body):
    mesh = _mat()
    for inter in _accepted(body, mesh, "mat", "kneel"):
        world, j = _world(mesh, inter), _joints(body, inter)
        v = inter.vertices.astype(np.float64)
        top = world.bounds[1, 2]
        for side in "LR":
            knee = j[f"lowerleg01.{side}"]
            near_knee = v[np.linalg.norm(v - knee, axis=1) < 0.09]
            assert _distances(world, near_knee).min() <= scene.CONTACT_THRESHOLD
            assert knee[2] < 0.15 and j[f"foot.{side}"][2] < 0.2  # shins down, about horizontal
            assert j[f"upperleg01.{side}"][2] > 0.35  # kneeling, not lying
        assert v[:, 2].min() > top - scene.PENETRATION_THRESHOLD
        assert inter.penetration <= scene.PENETRATION_THRESHOLD


@pytest.mark.parametrize("style", ["lie_back", "lie_front"])
def test_lying_puts_the_trunk_on_the_mat(body, style):
    mesh = _mat()
    for inter in _accepted(body, mesh, "mat", style):
        world = _world(mesh, inter)
        v = inter.vertices.astype(np.float64)
        trunk = np.concatenate([body.vertex_groups["torso"], body.vertex_groups["seat"]])
        assert _distances(world, v[trunk]).min() <= scene.CONTACT_THRESHOLD
        assert np.ptp(v[:, 2]) < 0.5  # flat on the floor
        facing = inter.body.root_rotation[0] @ np.array([0.0, -1.0, 0.0])
        assert facing[2] > 0.9 if style == "lie_back" else facing[2] < -0.9
        assert v[:, 2].min() > world.bounds[1, 2] - scene.PENETRATION_THRESHOLD
        assert inter.penetration <= scene.PENETRATION_THRESHOLD
        # The human box of a lying body is still a rotation with z up and x the body's left.
        box = synthetic._upright_box_rotation(np.asarray(inter.body.root_rotation[0]))
        np.testing.assert_allclose(box @ box.T, np.eye(3), atol=1e-9)
        left = inter.body.root_rotation[0] @ np.array([1.0, 0.0, 0.0])
        assert box[:, 2] @ [0, 0, 1] == pytest.approx(1.0) and box[:, 0] @ left > 0.9


def test_behave_frames_store_the_new_kinds_and_contact_frames_do_not():
    """A ball's frames: in behave mode over 16 seeds, nearby, kick and held frames, each with
    its interaction id; in contact mode, held only."""
    spec = next(s for s in synthetic.plan_shapes(0, 1) if s.category == "basketball" and s.split == "test")
    shape = synthetic.build_shape(spec)
    frame_shape = synthetic.FrameShape(0, shape["vertices"], shape["faces"], shape["contacts"])

    def kinds(mode):
        return {INTERACTION_KINDS[int(synthetic.generate_frame(
            synthetic.FrameSpec("test", 0, seed, "basketball", (frame_shape,), (32, 24), 30,
                                interactions=mode))["interaction"])] for seed in range(16)}

    assert kinds("behave") == {"nearby", "kick", "hold_ball"}
    assert kinds("contact") == {"hold_ball"}
