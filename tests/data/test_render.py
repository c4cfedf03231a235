"""Tests of the synthetic renderer and the camera sampler against analytic cases."""

import numpy as np
import pytest
import trimesh

from hoi_pipeline.data.render import (
    BACKGROUND,
    FLOOR,
    HUMAN,
    OBJECT,
    Light,
    Material,
    SceneMesh,
    render,
    sample_light,
    sample_material,
)
from hoi_pipeline.data.viewpoints import CameraRig, rig_viewpoint, sample_viewpoint
from hoi_pipeline.geometry.camera import behave_k1_intrinsics

PERSON_CENTRE = np.array([0.0, 0.0, 0.85])
OBJECT_CENTRE = np.array([0.1, -0.7, 0.225])


def scene_mesh(mesh: trimesh.Trimesh, instance_id: int, material=Material()) -> SceneMesh:
    return SceneMesh(mesh.vertices, mesh.faces, instance_id, material)


@pytest.fixture(scope="module")
def scene() -> list[SceneMesh]:
    """A capsule standing in for a person, a striped box in front of it, a checker floor."""
    person = trimesh.creation.capsule(height=1.26, radius=0.22, count=[48, 48])
    person.apply_translation(PERSON_CENTRE)
    box = trimesh.creation.box(extents=[0.5, 0.4, 0.45])
    box.apply_translation(OBJECT_CENTRE)
    corners = [[-5, -5, 0], [5, -5, 0], [5, 5, 0], [-5, 5, 0]]
    floor = trimesh.Trimesh(corners, [[0, 1, 2], [0, 2, 3]])
    return [
        scene_mesh(person, HUMAN, Material((0.8, 0.55, 0.45))),
        scene_mesh(box, OBJECT, Material((0.2, 0.4, 0.8), "stripes", (0.9, 0.9, 0.9), 0.08)),
        scene_mesh(floor, FLOOR, Material((0.55, 0.5, 0.45), "checker", (0.3, 0.3, 0.3), 0.5)),
    ]


def camera_looking_along_y(eye) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV camera at ``eye`` looking along world +Y, upright (image down = world -Z)."""
    R_cw = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    return R_cw, -R_cw @ np.asarray(eye, dtype=np.float64)


def sphere_at(centre, radius: float, instance_id: int) -> SceneMesh:
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=radius)
    sphere.apply_translation(centre)
    return scene_mesh(sphere, instance_id)


def test_uses_embree_not_the_numpy_fallback(scene):
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    assert all(isinstance(m.intersector, RayMeshIntersector) for m in scene)


def test_depth_masks_and_visibility_agree(scene):
    rng = np.random.default_rng(3)
    size = (160, 120)
    for _ in range(4):
        K, R_cw, t_cw = sample_viewpoint(rng, (PERSON_CENTRE + OBJECT_CENTRE) / 2, size=size)
        r = render(scene, K, R_cw, t_cw, rng, size=size)

        assert r.image.shape == (120, 160, 3) and r.image.dtype == np.uint8
        assert r.depth.shape == (120, 160) and r.depth.dtype == np.float32
        np.testing.assert_array_equal(r.depth > 0, r.instance != BACKGROUND)
        np.testing.assert_array_equal(r.human_mask, r.instance == HUMAN)
        np.testing.assert_array_equal(r.object_mask, r.instance == OBJECT)
        assert not np.any(r.object_mask & ~r.object_mask_full)
        assert r.object_mask_full.any()
        assert 0.0 <= r.visibility <= 1.0
        assert r.visibility == pytest.approx(r.object_mask.sum() / r.object_mask_full.sum())


def test_human_depth_is_the_human_ray_hit(scene):
    """Against trimesh's float64 numpy ray tracer, an implementation independent of embree."""
    from trimesh.ray.ray_triangle import RayMeshIntersector

    size = (160, 120)
    K = behave_k1_intrinsics(*size)
    R_cw, t_cw = camera_looking_along_y([0.3, -3.0, 1.0])
    r = render(scene, K, R_cw, t_cw, np.random.default_rng(0), size=size)
    # Pixels deep inside the mask, where both tracers must agree that the ray hits.
    m = r.human_mask
    interior = m[1:-1, 1:-1] & m[:-2, 1:-1] & m[2:, 1:-1] & m[1:-1, :-2] & m[1:-1, 2:]
    v, u = np.nonzero(interior)
    v, u = v[::3] + 1, u[::3] + 1
    assert len(v) > 50

    directions = np.stack([u, v, np.ones_like(u)], axis=1) @ np.linalg.inv(K).T @ R_cw
    origins = np.broadcast_to(-R_cw.T @ t_cw, directions.shape)
    points, ray, _ = RayMeshIntersector(scene[0].mesh).intersects_location(
        origins, directions, multiple_hits=False
    )
    assert len(ray) == len(v)
    z = (points @ R_cw.T + t_cw)[:, 2]
    np.testing.assert_allclose(r.depth[v[ray], u[ray]], z, atol=1e-4)


def test_sphere_depth_and_disc_area_are_analytic():
    size, f, distance, radius = (320, 240), 400.0, 3.0, 0.5
    K = np.array([[f, 0.0, 160.0], [0.0, f, 120.0], [0.0, 0.0, 1.0]])
    R_cw, t_cw = camera_looking_along_y([0.0, 0.0, 1.0])
    sphere = sphere_at([0.0, distance, 1.0], radius, OBJECT)
    r = render([sphere], K, R_cw, t_cw, np.random.default_rng(0), size=size)

    # Pixel [120, 160] is the principal point: its ray is the optical axis.
    assert r.depth[120, 160] == pytest.approx(distance - radius, abs=1e-3)
    # The silhouette is a cone of half-angle asin(r / d) around the axis.
    disc_radius = f * np.tan(np.arcsin(radius / distance))
    assert r.object_mask.sum() == pytest.approx(np.pi * disc_radius**2, rel=0.02)
    assert r.visibility == 1.0


def test_object_behind_a_larger_occluder_is_invisible():
    R_cw, t_cw = camera_looking_along_y([0.0, 0.0, 1.0])
    size = (160, 120)
    occluder = trimesh.creation.box(extents=[1.5, 0.2, 1.5])
    occluder.apply_translation([0.0, 2.0, 1.0])
    hidden = trimesh.creation.box(extents=[0.4, 0.4, 0.4])
    hidden.apply_translation([0.1, 3.5, 0.9])
    meshes = [scene_mesh(occluder, HUMAN), scene_mesh(hidden, OBJECT)]
    r = render(meshes, behave_k1_intrinsics(*size), R_cw, t_cw, np.random.default_rng(0), size=size)

    assert r.object_mask_full.sum() > 50
    assert not r.object_mask.any()
    assert r.visibility == 0.0


def test_same_seed_gives_identical_bytes(scene):
    def frame(seed):
        rng = np.random.default_rng(seed)
        K, R_cw, t_cw = sample_viewpoint(rng, OBJECT_CENTRE, size=(160, 120))
        return render(scene, K, R_cw, t_cw, rng, size=(160, 120), light=sample_light(rng))

    a, b, c = frame(9), frame(9), frame(10)
    for field in ("image", "depth", "instance", "human_mask", "object_mask", "object_mask_full"):
        assert getattr(a, field).tobytes() == getattr(b, field).tobytes(), field
    assert a.visibility == b.visibility
    assert a.image.tobytes() != c.image.tobytes()


def test_known_point_renders_where_K_projects_it():
    """A small sphere's mask is centred on the projection of its centre, to a fraction of a
    pixel: this pins the pixel-centre convention (integer coordinates) and K's layout."""
    size = (320, 240)
    K = np.array([[820.0, 0.0, 150.3], [0.0, 790.0, 127.8], [0.0, 0.0, 1.0]])
    R_cw, t_cw = camera_looking_along_y([0.2, -1.0, 1.3])
    centre = np.array([0.45, 1.5, 1.12])
    sphere = sphere_at(centre, 0.05, OBJECT)
    r = render([sphere], K, R_cw, t_cw, np.random.default_rng(0), size=size)

    cam = R_cw @ centre + t_cw
    expected = (K @ cam)[:2] / cam[2]
    v, u = np.nonzero(r.object_mask)
    # Perspective moves the silhouette's centre by f (r / d)^2 tan(angle) < 0.05 px here.
    np.testing.assert_allclose([u.mean(), v.mean()], expected, atol=0.15)
    # Depth at the nearest pixel: where its ray d = K^-1 (u, v, 1) (camera z = 1) first meets
    # the sphere, |t d - cam| = r.
    u0, v0 = np.round(expected).astype(int)
    d = np.linalg.solve(K, [u0, v0, 1.0])
    b, a, c = d @ cam, d @ d, cam @ cam - 0.05**2
    assert r.depth[v0, u0] == pytest.approx((b - np.sqrt(b * b - a * c)) / a, abs=1e-4)


def test_shadows_only_darken(scene):
    size = (160, 120)
    K = behave_k1_intrinsics(*size)
    R_cw, t_cw = camera_looking_along_y([0.3, -3.5, 1.5])
    light = Light(direction=(1.0, -0.6, 0.9))
    lit, shadowed = (
        render(scene, K, R_cw, t_cw, np.random.default_rng(0), size=size, light=light, shadows=s)
        for s in (False, True)
    )
    assert np.all(shadowed.image <= lit.image)
    darker = (shadowed.image < lit.image).any(axis=2)
    assert darker[shadowed.instance == FLOOR].sum() > 50


def test_checker_alternates_between_tiles():
    material = Material((1.0, 0.0, 0.0), "checker", (0.0, 0.0, 1.0), period=0.25)
    points = np.array([[0.1, 0.1, 0.0], [0.35, 0.1, 0.0], [0.35, 0.35, 0.0]])
    normals = np.tile([0.0, 0.0, 1.0], (3, 1))
    np.testing.assert_allclose(
        material.albedo(points, normals), [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]
    )


def test_sampled_lights_and_materials_are_valid():
    rng = np.random.default_rng(0)
    for _ in range(20):
        light = sample_light(rng)
        assert np.linalg.norm(light.direction) == pytest.approx(1.0)
        assert light.direction[2] > 0 and 0 < light.ambient < light.ambient + light.intensity <= 1.5
        material = sample_material(rng, period_range=(0.3, 1.0))
        assert material.pattern in ("plain", "checker", "stripes")
        assert 0.3 <= material.period <= 1.0
        for colour in (material.colour, material.pattern_colour):
            assert all(0.0 <= c <= 1.0 for c in colour)


def test_viewpoints_follow_their_ranges():
    rng = np.random.default_rng(0)
    target = np.array([0.3, -0.2, 0.8])
    for _ in range(50):
        K, R_cw, t_cw = sample_viewpoint(rng, target, target_jitter=0.0)
        np.testing.assert_allclose(K, behave_k1_intrinsics(320, 240))
        np.testing.assert_allclose(R_cw @ R_cw.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R_cw) == pytest.approx(1.0)
        eye = -R_cw.T @ t_cw
        offset = eye - target
        distance = np.linalg.norm(offset)
        assert 2.0 <= distance <= 4.5
        assert 0.0 <= np.degrees(np.arcsin(offset[2] / distance)) <= 35.0
        # The target lies on the optical axis, and the image is upright (no roll).
        cam = R_cw @ target + t_cw
        np.testing.assert_allclose((K @ cam)[:2] / cam[2], K[:2, 2], atol=1e-9)
        assert R_cw[0, 2] == pytest.approx(0.0, abs=1e-12) and R_cw[1, 2] < 0
    with pytest.raises(ValueError, match="4:3"):
        sample_viewpoint(rng, target, size=(320, 200))


def test_rig_cameras_keep_height_pitch_and_distance_and_see_the_scene_anywhere_in_the_area():
    rng = np.random.default_rng(0)
    rig = CameraRig(height=1.4, distance=2.5, look_height=0.9, area=0.5)
    target = np.array([0.3, -0.2, 0.8])
    spots = []
    for _ in range(200):
        K, R_cw, t_cw = rig_viewpoint(rng, target, rig)
        np.testing.assert_allclose(K, behave_k1_intrinsics(320, 240))
        np.testing.assert_allclose(R_cw @ R_cw.T, np.eye(3), atol=1e-12)
        eye = -R_cw.T @ t_cw
        assert eye[2] == pytest.approx(1.4)
        # The optical axis meets the look height at the rig's horizontal distance: a fixed pitch.
        axis = R_cw[2]
        steps = (0.9 - eye[2]) / axis[2]
        centre = eye + steps * axis
        assert np.linalg.norm((centre - eye)[:2]) == pytest.approx(2.5)
        assert np.degrees(np.arcsin(-axis[2])) == pytest.approx(np.degrees(np.arctan2(0.5, 2.5)))
        assert R_cw[0, 2] == pytest.approx(0.0, abs=1e-12)  # no roll
        spots.append((target - centre)[:2])
    radius = np.linalg.norm(spots, axis=1)
    assert radius.max() <= 0.5 + 1e-9
    # Uniform over the disc: half the spots lie within 1 / sqrt(2) of its radius.
    assert np.mean(radius < 0.5 / np.sqrt(2)) == pytest.approx(0.5, abs=0.1)
    with pytest.raises(ValueError, match="not positive"):
        rig_viewpoint(rng, target, CameraRig(distance=0.0))
    with pytest.raises(ValueError, match="4:3"):
        rig_viewpoint(rng, target, rig, size=(320, 200))


def test_low_visibility_frames_occur_naturally(scene):
    """Full azimuth puts the person between camera and object in some views (BEHAVE's
    < 30 % visible test subset), while most views see the object."""
    rng = np.random.default_rng(1)
    size = (64, 48)
    target = (PERSON_CENTRE + OBJECT_CENTRE) / 2
    visibility = []
    for _ in range(100):
        K, R_cw, t_cw = sample_viewpoint(rng, target, size=size)
        visibility.append(render(scene, K, R_cw, t_cw, rng, size=size, shadows=False).visibility)
    visibility = np.array(visibility)
    assert 0.02 <= np.mean(visibility < 0.3) <= 0.5
    assert np.mean(visibility > 0.9) > 0.3
