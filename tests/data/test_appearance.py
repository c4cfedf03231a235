"""The dataset stage's appearance modes (hoi_pipeline/data/appearance.py): plain keeps the generator's
frames and keys as they were, varied draws lights, materials, skin, clothes, backdrops and sensor
effects from the frame's seed and leaves the ground truth alone."""

import numpy as np
import pytest
import trimesh

from hoi_pipeline.data import appearance, synthetic
from hoi_pipeline.data.render import FLOOR, HUMAN, OBJECT, Light, Material, SceneMesh, render
from hoi_pipeline.data.render import sample_light, sample_material
from hoi_pipeline.engine.errors import ConfigError

SIZE = (64, 48)


def _camera(eye, size=SIZE):
    """K, R_cw, t_cw of a camera at ``eye`` looking along world +Y, upright."""
    R_cw = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
    f = 0.9 * size[0]
    K = np.array([[f, 0.0, (size[0] - 1) / 2], [0.0, f, (size[1] - 1) / 2], [0.0, 0.0, 1.0]])
    return K, R_cw, -R_cw @ np.asarray(eye, np.float64)


def _scene(human=Material(), obj=Material(), floor=Material()):
    """A capsule for a person, a box beside it, a floor square."""
    person = trimesh.creation.capsule(height=1.26, radius=0.22, count=[24, 24])
    person.apply_translation([0.0, 0.0, 0.85])
    box = trimesh.creation.box(extents=[0.5, 0.4, 0.45])
    box.apply_translation([0.6, -0.3, 0.225])
    s = 5.0
    floor_v = np.array([[-s, -s, 0.0], [s, -s, 0.0], [s, s, 0.0], [-s, s, 0.0]])
    return [SceneMesh(person.vertices, person.faces, HUMAN, human), SceneMesh(box.vertices, box.faces, OBJECT, obj),
            SceneMesh(floor_v, [[0, 1, 2], [0, 2, 3]], FLOOR, floor)]


def test_plain_draws_what_the_generator_drew_before_the_modes():
    """The generator's old calls (three sample_material, sample_light, render with its backdrop) and
    sample_look('plain') + render give the same bytes from the same seed."""
    K, R_cw, t_cw = _camera([0.2, -3.5, 1.0])
    for seed in range(3):
        rng = np.random.default_rng(seed)
        materials = sample_material(rng), sample_material(rng), sample_material(rng, period_range=(0.3, 1.0))
        old = render(_scene(*materials), K, R_cw, t_cw, rng, size=SIZE,
                     light=sample_light(rng, elevation_range=(20.0, 60.0)), background_cells=7)
        rng = np.random.default_rng(seed)
        look = appearance.sample_look(rng, "plain", SIZE, (20.0, 60.0), 7)
        assert look.background is None
        new = render(_scene(look.human, look.object, look.floor), K, R_cw, t_cw, rng, size=SIZE,
                     light=look.lights, background_cells=7, background=look.background)
        assert old.image.tobytes() == new.image.tobytes()
        assert old.depth.tobytes() == new.depth.tobytes()


def test_one_white_light_is_the_same_as_a_list_of_it():
    K, R_cw, t_cw = _camera([0.2, -3.5, 1.0])
    light = Light(direction=(0.4, -0.7, 0.6), intensity=0.6, ambient=0.3)
    one = render(_scene(), K, R_cw, t_cw, np.random.default_rng(0), size=SIZE, light=light)
    listed = render(_scene(), K, R_cw, t_cw, np.random.default_rng(0), size=SIZE, light=[light])
    assert one.image.tobytes() == listed.image.tobytes()


@pytest.mark.parametrize("name, default, other", [("appearance", "plain", "varied"), ("interactions", "contact", "behave")])
def test_the_default_look_or_mix_keeps_the_dataset_key_and_the_other_changes_it(tmp_path, name, default, other):
    from tests.conftest import Project

    project = Project(tmp_path)
    key = lambda sets: project.runner(sets=sets).state("dataset", {}).key
    assert key([f"dataset.{name}={default}"]) == key([])
    assert key([f"dataset.{name}={other}"]) != key([])


@pytest.mark.parametrize("name, other, unknown, known", [("appearance", "varied", "photoreal", "plain, varied"),
                                                          ("interactions", "behave", "all", "contact, behave")])
def test_an_unknown_look_or_mix_or_one_for_behave_frames_is_a_config_error(name, other, unknown, known):
    from stages.dataset import Params, check

    check(Params(**{name: other}))
    with pytest.raises(ConfigError, match=f"dataset.{name}: '{unknown}' is not one of {known}"):
        check(Params(**{name: unknown}))
    with pytest.raises(ConfigError, match=f"dataset.{name}: read with source=synthetic only"):
        check(Params(source="behave", root="/nowhere", **{name: other}))


def test_coloured_lights_shade_in_colour_and_each_casts_its_shadow():
    """A white floor and box under a warm light from +x and a cool one from -x, seen from above: the
    floor shows the full light and, on either side of the box, the shadow of each light (lit by the
    other one only), in colour."""
    white = Material((1.0, 1.0, 1.0))
    size, eye = (96, 72), np.array([0.0, -4.0, 3.0])
    K, R_cw, _ = _camera(eye, size)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.6), -np.sin(0.6)], [0.0, np.sin(0.6), np.cos(0.6)]])
    R_cw = tilt @ R_cw  # pitched down towards the box
    warm_colour, cool_colour, ambient = np.array([1.3, 1.0, 0.7]), np.array([0.7, 1.0, 1.3]), np.array([0.8, 1.0, 1.2])
    warm = Light(direction=(1.0, 0.0, 0.8), intensity=0.5, ambient=0.1, colour=tuple(warm_colour),
                 ambient_colour=tuple(ambient))
    cool = Light(direction=(-1.0, 0.0, 0.8), intensity=0.3, ambient=0.0, colour=tuple(cool_colour))
    r = render(_scene(white, white, white)[1:], K, R_cw, -R_cw @ eye, np.random.default_rng(0), size=size,
               light=[warm, cool])
    pixels = r.image[r.instance == FLOOR].astype(int)
    lambert = 0.8 / np.sqrt(1.64)  # both lights on the floor's normal (0, 0, 1)
    expected = {"full": 0.1 * ambient + lambert * (0.5 * warm_colour + 0.3 * cool_colour),
                "warm only": 0.1 * ambient + lambert * 0.5 * warm_colour,
                "cool only": 0.1 * ambient + lambert * 0.3 * cool_colour}
    for name, shade in expected.items():
        level = np.clip(shade, 0.0, 1.0) * 255.0
        near = np.abs(pixels - level).max(axis=1) <= 1.0
        assert near.sum() >= 5, name
    assert np.ptp(expected["warm only"]) > 0.1 and np.ptp(expected["cool only"]) > 0.1  # not grey


def test_sampled_lights_are_one_to_three_tinted_and_bounded():
    counts, colours = set(), []
    for seed in range(60):
        lights = appearance.sample_lights(np.random.default_rng(seed), (10.0, 40.0))
        counts.add(len(lights))
        assert lights[0].ambient > 0 and all(l.ambient == 0 for l in lights[1:])
        assert lights[0].ambient + sum(l.intensity for l in lights) <= 1.5 + 1e-9
        for l in lights:
            elevation = np.rad2deg(np.arcsin(l.direction[2] / np.linalg.norm(l.direction)))
            assert 10.0 - 1e-9 <= elevation <= 40.0 + 1e-9
            assert np.mean(l.colour) == pytest.approx(1.0)
            colours.append(l.colour)
    assert counts == {1, 2, 3}
    red_minus_blue = np.array([c[0] - c[2] for c in colours])
    assert red_minus_blue.max() > 0.3 and red_minus_blue.min() < -0.15  # warm and cool whites


def test_sensor_effects_are_seeded_and_change_the_image():
    rng = np.random.default_rng(0)
    image = (appearance.sample_background(rng, 48, 64).clip(0, 1) * 255).astype(np.uint8)
    changed = 0
    for seed in range(30):
        a = appearance.apply_sensor(image, np.random.default_rng(seed))
        b = appearance.apply_sensor(image, np.random.default_rng(seed))
        assert a.dtype == np.uint8 and a.shape == image.shape
        assert a.tobytes() == b.tobytes()
        changed += a.tobytes() != image.tobytes()
    assert changed >= 25


def test_value_noise_is_in_range_smooth_and_seeded():
    points = np.random.default_rng(0).uniform(-5, 5, (2000, 3))
    n = appearance.value_noise(points, seed=3)
    assert 0.0 <= n.min() and n.max() <= 1.0 and n.std() > 0.05
    np.testing.assert_array_equal(n, appearance.value_noise(points, seed=3))
    assert not np.allclose(n, appearance.value_noise(points, seed=4))
    near = appearance.value_noise(points + 1e-4, seed=3)
    assert np.abs(near - n).max() < 1e-2


@pytest.fixture(scope="module")
def anny_layout():
    """The Anny identity body (vertices, faces) and its BodyLayout."""
    from hoi_pipeline.human.anny_body import get_body

    body = get_body()
    vertices = body(body.identity_params()).vertices[0].detach().cpu().numpy().astype(np.float64)
    return vertices, body.faces.cpu().numpy(), synthetic._body_layout()


def test_bodies_wear_skin_and_two_garments(anny_layout):
    vertices, faces, layout = anny_layout
    z = vertices[faces].mean(axis=1)[:, 2]
    assert set(np.unique(layout.part)) == set(range(6))
    assert z[layout.part == appearance.HEAD].min() > z[layout.part == appearance.TORSO].mean() > \
        z[layout.part == appearance.LEG].mean() > z[layout.part == appearance.FOOT].mean()
    centroids = vertices[faces].mean(axis=1)
    normals = np.tile([0.0, -1.0, 0.0], (len(faces), 1))
    differing = 0
    for seed in range(10):
        material = appearance.sample_body_material(np.random.default_rng(seed), layout)
        region = material.face_region
        assert np.all(region[layout.part == appearance.HEAD] == appearance.SKIN)
        assert np.all(region[layout.part == appearance.HAND] == appearance.SKIN)
        assert np.all(region[layout.part == appearance.TORSO] == appearance.UPPER)
        assert np.all(region[(layout.part == appearance.LEG) & (layout.progress < 0.25)] == appearance.LOWER)
        albedo = material.albedo(centroids, normals, np.arange(len(faces)))
        skin = albedo[region == appearance.SKIN].mean(axis=0)
        lightest, darkest = appearance.MONK_SKIN_TONES[0], appearance.MONK_SKIN_TONES[-1]
        assert np.all(skin <= lightest * 1.06) and np.all(skin >= darkest * 0.8)
        means = [albedo[region == r].mean(axis=0) for r in (appearance.SKIN, appearance.UPPER, appearance.LOWER)]
        differing += min(np.abs(a - b).max() for i, a in enumerate(means) for b in means[i + 1:]) > 0.03
    assert differing >= 8  # skin, top and bottom apart, bar a chance match


@pytest.fixture(scope="module")
def frame_spec():
    """A test-split stool frame of 64 x 48 pixels (no Runner: generate_frame on one FrameSpec)."""
    shape_specs = [s for s in synthetic.plan_shapes(0, 1) if s.category == "stool" and s.split == "test"]
    shapes = tuple(synthetic.FrameShape(i, s["vertices"], s["faces"], s["contacts"])
                   for i, s in enumerate(synthetic.build_shape(spec) for spec in shape_specs))
    return synthetic.FrameSpec("test", 0, 1234, "stool", shapes, SIZE, max_tries=30)


def test_varied_frames_are_seeded_and_keep_the_ground_truth(frame_spec):
    """Same seed, same bytes; another seed, another image; against plain with the same seed the same
    scene, camera, masks and depth (the look is drawn after them, the sensor touches the image only)
    and another image, with more than one colour on the body."""
    import dataclasses

    varied = dataclasses.replace(frame_spec, appearance="varied")
    a, b = synthetic.generate_frame(varied), synthetic.generate_frame(varied)
    for k in a:
        assert np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes(), k
    other = synthetic.generate_frame(dataclasses.replace(varied, seed=frame_spec.seed + 1))
    assert other["image"].tobytes() != a["image"].tobytes()
    plain = synthetic.generate_frame(frame_spec)
    for k in plain:
        if k != "image":
            assert np.asarray(plain[k]).tobytes() == np.asarray(a[k]).tobytes(), k
    assert plain["image"].tobytes() != a["image"].tobytes()
    assert a["human_mask"].sum() > 20
