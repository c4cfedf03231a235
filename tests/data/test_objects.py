import json
import time

import numpy as np
import pytest

from hoi_pipeline.data.categories import CATEGORIES, CATEGORY_NAMES, category, category_id
from hoi_pipeline.data.objects import contact_regions, make_object

BEHAVE_OBJECTS = (
    "backpack basketball boxlarge boxlong boxmedium boxsmall boxtiny chairblack chairwood keyboard "
    "monitor plasticcontainer stool suitcase tablesmall tablesquare toolbox trashbin yogaball yogamat"
).split()
SEEDS = (0, 1, 2, 3)

# Plausible real sizes (metres) of the largest AABB side per category.
LARGEST_SIDE = {
    "backpack": (0.35, 0.65), "basketball": (0.22, 0.25), "boxlarge": (0.45, 0.70),
    "boxlong": (0.65, 1.00), "boxmedium": (0.35, 0.55), "boxsmall": (0.25, 0.40),
    "boxtiny": (0.12, 0.26), "chairblack": (0.70, 1.10), "chairwood": (0.70, 1.10),
    "keyboard": (0.28, 0.50), "monitor": (0.40, 0.70), "plasticcontainer": (0.30, 0.70),
    "stool": (0.35, 0.60), "suitcase": (0.50, 1.25), "tablesmall": (0.40, 0.85),
    "tablesquare": (0.60, 0.95), "toolbox": (0.30, 0.60), "trashbin": (0.25, 0.60),
    "yogaball": (0.50, 0.80), "yogamat": (0.55, 1.90),
}


@pytest.fixture(scope="module")
def objects():
    """(category, seed) -> (mesh, params), built once for the whole module."""
    return {(c, s): make_object(c, np.random.default_rng(s)) for c in CATEGORY_NAMES for s in SEEDS}


def test_categories_are_behave_order_with_valid_kinds():
    assert list(CATEGORY_NAMES) == BEHAVE_OBJECTS
    assert [category_id(name) for name in BEHAVE_OBJECTS] == list(range(20))
    assert {c.symmetry for c in CATEGORIES} <= {"none", "z2", "z4", "zinf", "full"}
    assert {c.interaction for c in CATEGORIES} <= {"sit", "carry", "push", "touch", "hold_ball", "mat"}
    assert {c.name for c in CATEGORIES if c.interaction == "sit"} == {"chairblack", "chairwood", "stool"}
    assert category("yogaball").symmetry == "full" and category("chairwood").symmetry == "none"
    with pytest.raises(KeyError, match="unknown object category 'sofa'"):
        category("sofa")


def test_unknown_category_is_refused():
    with pytest.raises(KeyError, match="sofa"):
        make_object("sofa", np.random.default_rng(0))


@pytest.mark.parametrize("name", CATEGORY_NAMES)
def test_object_is_one_watertight_canonical_solid(objects, name):
    for seed in SEEDS:
        mesh, params = objects[name, seed]
        assert params["category"] == name
        json.dumps(params)  # params go into artifact attributes as they are
        assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0, (name, seed)
        assert mesh.body_count == 1, (name, seed)
        np.testing.assert_allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-9)
        assert len(mesh.faces) <= 6000, (name, seed, len(mesh.faces))


@pytest.mark.parametrize("name", CATEGORY_NAMES)
def test_size_is_plausible(objects, name):
    lo, hi = LARGEST_SIDE[name]
    for seed in SEEDS:
        largest = objects[name, seed][0].extents.max()
        assert lo <= largest <= hi, (name, seed, largest)


@pytest.mark.parametrize("name", CATEGORY_NAMES)
def test_two_seeds_give_different_shapes(objects, name):
    a, b = objects[name, 0][0], objects[name, 1][0]
    extent_change = np.abs(a.extents - b.extents).max()
    volume_change = abs(a.volume - b.volume) / max(a.volume, b.volume)
    assert extent_change > 0.002 or volume_change > 0.02, (name, extent_change, volume_change)


def test_same_seed_gives_identical_mesh_and_params():
    for name in CATEGORY_NAMES:
        a, pa = make_object(name, np.random.default_rng(7))
        b, pb = make_object(name, np.random.default_rng(7))
        assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces), name
        assert pa == pb, name


def test_global_random_state_is_untouched():
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    for name in CATEGORY_NAMES:
        make_object(name, np.random.default_rng(11))
    assert np.array_equal(np.random.get_state()[1], before)


def test_generation_is_fast():
    # Loose bound (about 10x the measured mean of ~8 ms) so a shared machine does not flake.
    start = time.perf_counter()
    for name in CATEGORY_NAMES:
        make_object(name, np.random.default_rng(5))
    assert (time.perf_counter() - start) / len(CATEGORY_NAMES) < 0.1


@pytest.mark.parametrize("name", ["chairblack", "chairwood", "stool"])
def test_seat_height_is_a_real_seat_height(objects, name):
    for seed in SEEDS:
        mesh, params = objects[name, seed]
        seat = contact_regions(name, mesh, params)["seat"]
        height = seat[2] - mesh.bounds[0, 2]
        assert 0.38 <= height <= 0.55, (name, seed, height)
        assert abs(height - params["seat_height"]) < 0.01


@pytest.mark.parametrize("name", ["tablesmall", "tablesquare"])
def test_table_top_is_the_highest_surface(objects, name):
    for seed in SEEDS:
        mesh, params = objects[name, seed]
        top = contact_regions(name, mesh, params)["top"]
        assert top[2] == pytest.approx(mesh.bounds[1, 2])
        assert 0.38 <= top[2] - mesh.bounds[0, 2] <= 0.8


@pytest.mark.parametrize("name", ["trashbin", "plasticcontainer"])
def test_open_container_is_hollow_with_an_open_top(objects, name):
    for seed in SEEDS:
        mesh, params = objects[name, seed]
        regions = contact_regions(name, mesh, params)
        floor = mesh.bounds[0, 2]
        inside_cavity = regions["cavity"]
        just_below_rim = regions["top"] - [0.0, 0.0, 0.01]
        in_the_bottom = [0.0, 0.0, floor + params["bottom_thickness"] / 2]
        assert list(mesh.contains([inside_cavity, just_below_rim, in_the_bottom])) == [False, False, True]
        # Thin walls: the solid fills a small part of its convex hull.
        assert mesh.volume < 0.35 * mesh.convex_hull.volume, (name, seed)


@pytest.mark.parametrize("name", CATEGORY_NAMES)
def test_contact_regions_are_named_points_on_the_object(objects, name):
    for seed in SEEDS:
        mesh, params = objects[name, seed]
        regions = contact_regions(name, mesh, params)
        assert {"top", "left_grip", "right_grip"} <= set(regions)
        assert regions["left_grip"][0] < 0.0 < regions["right_grip"][0]
        for region, point in regions.items():
            assert point.shape == (3,) and point.dtype == np.float64
            assert np.all(point >= mesh.bounds[0] - 0.01) and np.all(point <= mesh.bounds[1] + 0.01), (name, region)


def test_front_is_minus_y(objects):
    for seed in SEEDS:
        for chair in ("chairblack", "chairwood"):
            regions = contact_regions(chair, *objects[chair, seed])
            assert regions["backrest"][1] > regions["seat"][1] + 0.1  # a seated person faces -Y
        pack = contact_regions("backpack", *objects["backpack", seed])
        assert pack["left_strap"][1] < 0.0 and pack["right_strap"][1] < 0.0  # the wearer is at -Y
        # The screen faces -Y: nothing in front of it, the monitor's own body behind it.
        screen_mesh, screen_params = objects["monitor", seed]
        screen = contact_regions("monitor", screen_mesh, screen_params)["screen"]
        hits = screen_mesh.ray.intersects_any([screen - [0, 0.001, 0], screen + [0, 0.001, 0]], [[0, -1, 0], [0, 1, 0]])
        assert list(hits) == [False, True]


def test_contact_regions_refuse_a_moved_mesh_or_wrong_category(objects):
    mesh, params = objects["stool", 0]
    with pytest.raises(ValueError, match="not a 'chairwood'"):
        contact_regions("chairwood", mesh, params)
    with pytest.raises(ValueError, match="canonical frame"):
        contact_regions("stool", mesh.copy().apply_translation([0.0, 0.0, 1.0]), params)
