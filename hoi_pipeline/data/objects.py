"""Procedural 3D objects for the 20 BEHAVE categories, at real-world sizes in metres.

    make_object(category, rng) -> (mesh, params)
    contact_regions(category, mesh, params) -> {name: (3,) float64 point}

Every mesh is one watertight solid (closed, consistently wound, positive volume) built from
trimesh.creation primitives joined with manifold3d booleans, in the object canonical frame of
docs/CONVENTIONS.md: Z up, front towards -Y (the side a person faces the object from; a seated
person faces -Y, so a chair's backrest is on +Y), centred on its axis-aligned bounding-box
centre. Objects that stand on the floor rest on z = mesh.bounds[0, 2]. Open containers
(trashbin, plasticcontainer) are solids with a cavity and thin walls, like a real scan.

`params` is a JSON-ready dict: "category", the sampled shape parameters (metres, radians,
choices as strings, flags as bools; listed per category below) and "contacts", the contact
points in the canonical frame that `contact_regions` returns.

Contact points (canonical frame, metres). "left" is -X and "right" is +X in every category:
the hands of a person standing at the front (-Y) facing the object. Every category has
'top', 'left_grip' and 'right_grip':

- chairblack, chairwood: 'seat' (top centre of the seat), 'backrest' (front face of the
  backrest at 2/3 of its height), 'top' (top centre of the backrest), 'left_grip'/'right_grip'
  (tops of the backrest posts, to lift or drag the chair), 'left_armrest'/'right_armrest'
  (top centre of each armrest) when it has armrests.
- stool: 'seat' = 'top' (top centre of the seat), grips on the seat rim at -X/+X.
- tablesmall, tablesquare: 'top' (centre of the top surface; its z is the table height above
  the floor plus mesh.bounds[0, 2]), 'front_edge' (middle of the front edge of the top),
  grips at the middle of the -X/+X edges of the top.
- boxes, toolbox: 'top' (top centre), grips at the centres of the -X/+X faces (at the hand
  holes when the box has them); toolbox also 'handle' (centre of its grip bar).
- suitcase: 'top' (top centre of the body), 'handle' (telescopic grip, behind at +Y),
  'top_handle' (carry handle) when it has one, grips on the -X/+X faces.
- backpack: straps on the -Y side (the wearer stands at -Y): 'left_strap'/'right_strap'
  (upper strap, where it goes over the shoulder), 'handle' (top loop), 'top', grips on the
  -X/+X faces.
- plasticcontainer, trashbin: 'top' (centre of the opening), 'cavity' (a point inside the
  hollow, outside the solid), grips on the rim at -X/+X.
- monitor: 'screen' (centre of the screen's front face), 'top' (middle of the screen's top
  edge), grips at the middle of the screen's -X/+X edges.
- keyboard: 'top' (centre of the key tops), 'left_hand'/'right_hand' (on the F and J keys),
  grips at the -X/+X ends.
- basketball, yogaball: 'top' (top of the ball), grips at the -X/+X extremes.
- yogamat: rolled: 'top' (top of the roll), grips on top of the roll at -X/+X; flat: 'top'
  (centre of the top face, where a person stands), grips on the -Y end's corners (where it
  is picked up to roll it).

Parameters per category (besides "category" and "contacts"):

- chairblack, chairwood: seat_width, seat_depth, seat_height (top of seat above the floor),
  seat_thickness, padding_radius, leg_shape ('round'|'square'), leg_thickness, leg_inset,
  leg_splay, stretchers, stretcher_height, backrest_style ('solid'|'slats'|'ladder'),
  backrest_height (above the seat), backrest_thickness, backrest_tilt, backrest_fill
  (solid: share of the height the panel covers), rail_height and slat_count (slats: rails
  and vertical slats; ladder: slat_count - 1 horizontal rails), armrests, armrest_height,
  armrest_width. chairwood: wooden (square legs, slats and ladders,
  stretchers); chairblack: padded (thick rounded seat and backrest, tube legs, armrests).
- stool: seat_shape ('round'|'square'), seat_size (diameter or side), seat_thickness,
  seat_height, leg_shape, leg_thickness, leg_inset, leg_splay, rails, rail_height.
- tablesmall, tablesquare: top_shape ('rect'|'round'|'square'), width, depth, height,
  top_thickness, corner_radius, leg_style ('four'|'pedestal'), leg_shape, leg_thickness,
  leg_inset, apron, apron_height, base_shape ('disc'|'cross'), base_radius.
- boxlarge, boxlong, boxmedium, boxsmall, boxtiny: width, depth, height, edge_radius,
  lid_height (0 = no lid), lid_overhang, hand_holes, hand_hole_width, hand_hole_height.
- basketball: radius, seam_width, seam_depth, curved_seam_angle. yogaball: radius, squash
  (height / width, an underinflated or loaded ball).
- backpack: width, depth, height, corner_radius, pocket, pocket_width, pocket_height,
  pocket_depth, strap_spacing, strap_bulge, strap_radius, handle_height.
- suitcase: width, depth, height, corner_radius, wheel_count, wheel_radius,
  handle_extension, handle_spacing, top_handle.
- monitor: screen_width, screen_aspect, screen_thickness, screen_tilt, screen_elevation,
  housing_depth, housing_fraction, neck_shape ('bar'|'round'), neck_width, neck_depth,
  base_shape ('disc'|'plate'), base_width, base_depth, base_thickness.
- keyboard: width, depth, front_height, back_height, numpad, rows, key_pitch, key_fill,
  key_height, margin.
- trashbin: bottom_radius, top_radius, height, wall, bottom_thickness, lip, lip_width,
  lip_height. plasticcontainer: width, depth, height, taper, corner_radius, wall,
  bottom_thickness, lip, lip_width, lip_height.
- toolbox: width, depth, height, edge_radius, lid_height, lid_overhang, handle_style
  ('bar'|'arch'), handle_length, handle_height, handle_thickness, latches.
- yogamat: form ('rolled'|'flat'), width, length, thickness; rolled: core_radius,
  outer_radius (from the rolled-up area), bands, band_offset; flat: corner_radius.

Sizes are estimates of the real BEHAVE objects and of common variants of them. Parameters
of parts an object does not have (an armrest height without armrests) are still drawn and
recorded, so that the choices do not shift the random stream of the other parameters.

This module imports trimesh: import it lazily (inside functions) from anything the CLI loads.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from functools import partial

import numpy as np
import trimesh
from trimesh import creation
from trimesh.transformations import rotation_matrix, translation_matrix

from hoi_pipeline.data.categories import CATEGORY_NAMES

Contacts = dict[str, np.ndarray]
Builder = Callable[[np.random.Generator], tuple[trimesh.Trimesh, dict, Contacts]]

_ROUND_SECTIONS = 16  # legs, rods, wheels: smooth enough at these sizes, few faces
_DISC_SECTIONS = 40  # large round parts (table tops, bins, balls' seams)
_EMBED = 0.002  # parts overlap by this much so that unions fuse them into one solid


# ---------------------------------------------------------------- sampling


def _uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _chance(rng: np.random.Generator, p: float) -> bool:
    return bool(rng.random() < p)


def _pick(rng: np.random.Generator, options: Sequence[str]) -> str:
    return str(options[int(rng.integers(len(options)))])


# ---------------------------------------------------------------- primitives


def _point(x: float, y: float, z: float) -> np.ndarray:
    return np.array([x, y, z], dtype=np.float64)


def _box(lo: Sequence[float], hi: Sequence[float]) -> trimesh.Trimesh:
    return creation.box(bounds=np.array([lo, hi], dtype=np.float64))


def _hull(points: np.ndarray) -> trimesh.Trimesh:
    return trimesh.convex.convex_hull(np.asarray(points, dtype=np.float64).reshape(-1, 3))


def _rounding_offsets(radius: float, vertical_radius: float) -> np.ndarray:
    """Points whose Minkowski sum with a box's inner corners rounds its edges."""
    if vertical_radius <= 0.0:
        # Vertical edges only: a circle gives evenly rounded corners on a flat top.
        angles = np.linspace(0.0, 2.0 * np.pi, _ROUND_SECTIONS, endpoint=False)
        return np.stack([radius * np.cos(angles), radius * np.sin(angles), np.zeros_like(angles)], axis=1)
    return creation.icosphere(subdivisions=1).vertices * [radius, radius, vertical_radius]


def _rounded_box(
    lo: Sequence[float],
    hi: Sequence[float],
    radius: float = 0.0,
    vertical_radius: float | None = None,
    bottom_inset: float = 0.0,
) -> trimesh.Trimesh:
    """Box from `lo` to `hi` with edges rounded by `radius`, as a convex hull.

    vertical_radius rounds the top and bottom edges (defaults to radius; 0 keeps the top and
    bottom flat and rounds only the vertical edges); bottom_inset narrows the bottom face by
    that much on each side (a tapered tub).
    """
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    rz = radius if vertical_radius is None else vertical_radius
    corners = []
    for z, inset in ((lo[2] + rz, bottom_inset), (hi[2] - rz, 0.0)):
        x0, x1 = lo[0] + radius + inset, hi[0] - radius - inset
        y0, y1 = lo[1] + radius + inset, hi[1] - radius - inset
        corners += [(x0, y0, z), (x1, y0, z), (x0, y1, z), (x1, y1, z)]
    if radius <= 0.0 and rz <= 0.0:
        return _hull(np.array(corners))
    offsets = _rounding_offsets(radius, rz)
    return _hull(np.array(corners)[:, None, :] + offsets[None, :, :])


def _strut(p0: Sequence[float], p1: Sequence[float], thickness: float, shape: str = "round") -> trimesh.Trimesh:
    """A leg, rail or rod from p0 to p1: a cylinder ('round') or a square bar ('square')."""
    p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
    if shape == "round":
        return creation.cylinder(radius=thickness / 2.0, segment=np.array([p0, p1]), sections=_ROUND_SECTIONS)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
    transform[:3, 3] = (p0 + p1) / 2.0
    return creation.box(extents=[thickness, thickness, length], transform=transform)


def _tube_path(points: Sequence[Sequence[float]], radius: float) -> list[trimesh.Trimesh]:
    """Capsules along a polyline: straps, arched handles; round joints fuse in a union."""
    points = np.asarray(points, dtype=np.float64)
    tubes = []
    for p0, p1 in zip(points[:-1], points[1:]):
        axis = p1 - p0
        length = float(np.linalg.norm(axis))
        transform = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis / length)
        transform[:3, 3] = (p0 + p1) / 2.0
        tubes.append(creation.capsule(height=length, radius=radius, count=[8, 8], transform=transform))
    return tubes


def _arched_handle(
    half_length: float, y: float, anchor_z: float, grip_z: float, radius: float
) -> list[trimesh.Trimesh]:
    """A handle along X: feet sunk to anchor_z at +-half_length, a straight grip at grip_z."""
    shoulder = 0.8 * half_length
    points = [[-half_length, y, anchor_z], [-shoulder, y, grip_z], [shoulder, y, grip_z], [half_length, y, anchor_z]]
    return _tube_path(points, radius)


def _disc(radius: float, z0: float, z1: float, sections: int = _DISC_SECTIONS) -> trimesh.Trimesh:
    """A cylinder on the Z axis from z0 to z1: round seats, table tops, bases."""
    return creation.cylinder(radius=radius, segment=[[0.0, 0.0, z0], [0.0, 0.0, z1]], sections=sections)


def _solid(parts: Sequence[trimesh.Trimesh], cavities: Sequence[trimesh.Trimesh] = ()) -> trimesh.Trimesh:
    """Union of the parts minus the cavities: one watertight solid (manifold3d engine).

    The volume check is skipped: every part comes from the closed primitives above, it costs
    more than the boolean itself, and the tests check the result is a volume.
    """
    body = parts[0] if len(parts) == 1 else trimesh.boolean.union(parts, engine="manifold", check_volume=False)
    if cavities:
        body = trimesh.boolean.difference([body, *cavities], engine="manifold", check_volume=False)
    return body


def _transformed(matrix: np.ndarray, meshes: Sequence[trimesh.Trimesh]) -> list[trimesh.Trimesh]:
    return [m.apply_transform(matrix) for m in meshes]


def _apply(matrix: np.ndarray, point: Sequence[float]) -> np.ndarray:
    return trimesh.transform_points(np.asarray([point], dtype=np.float64), matrix)[0]


def _side_grips(half_width: float, y: float, z: float) -> Contacts:
    return {"left_grip": _point(-half_width, y, z), "right_grip": _point(half_width, y, z)}


def _lidded_box(
    width: float, depth: float, height: float, radius: float, lid_height: float, overhang: float
) -> list[trimesh.Trimesh]:
    """A box whose top `lid_height` is a lid `overhang` wider on each side (0 height: no lid)."""
    if lid_height <= 0.0:
        return [_rounded_box([-width / 2, -depth / 2, 0.0], [width / 2, depth / 2, height], radius)]
    base = _rounded_box(
        [-width / 2 + overhang, -depth / 2 + overhang, 0.0],
        [width / 2 - overhang, depth / 2 - overhang, height - lid_height + _EMBED],
        radius,
    )
    lid = _rounded_box([-width / 2, -depth / 2, height - lid_height], [width / 2, depth / 2, height], radius)
    return [base, lid]


def _four_corners(half_x: float, half_y: float) -> list[tuple[float, float]]:
    return [(sx * half_x, sy * half_y) for sx in (-1.0, 1.0) for sy in (-1.0, 1.0)]


def _splayed_legs(
    corners: Sequence[tuple[float, float]], top_z: float, splay: float, thickness: float, shape: str
) -> tuple[list[trimesh.Trimesh], list[tuple[np.ndarray, np.ndarray]]]:
    """Legs from the floor up to top_z under `corners`, feet pushed out by `splay` (m)."""
    legs, segments = [], []
    for x, y in corners:
        outward = np.array([x, y]) / max(np.hypot(x, y), 1e-9)
        foot = _point(*(np.array([x, y]) + splay * outward), 0.0)
        top = _point(x, y, top_z)
        legs.append(_strut(foot, top, thickness, shape))
        segments.append((foot, top))
    return legs, segments


def _leg_rails(
    segments: Sequence[tuple[np.ndarray, np.ndarray]], height: float, thickness: float
) -> list[trimesh.Trimesh]:
    """A ring of rails joining the four legs of _splayed_legs(_four_corners(...)) at `height`."""
    def at_height(segment):
        foot, top = segment
        return foot + (top - foot) * (height - foot[2]) / (top[2] - foot[2])

    # _four_corners order is (-,-), (-,+), (+,-), (+,+); this visits them around the seat.
    points = [at_height(segments[i]) for i in (0, 1, 3, 2)]
    return [_strut(points[i], points[(i + 1) % 4], thickness) for i in range(4)]


# ---------------------------------------------------------------- seats


_CHAIR_STYLES = {
    "chairwood": dict(
        seat_width=(0.40, 0.48), seat_depth=(0.38, 0.46), seat_height=(0.43, 0.48),
        seat_thickness=(0.02, 0.035), padding_radius=(0.002, 0.006), p_round_legs=0.3,
        leg_thickness=(0.03, 0.045), backrest_styles=("slats", "ladder", "solid"),
        backrest_height=(0.35, 0.50), backrest_thickness=(0.015, 0.025), backrest_fill=(0.35, 0.7),
        p_stretchers=0.7, p_armrests=0.15,
    ),
    "chairblack": dict(
        seat_width=(0.42, 0.52), seat_depth=(0.40, 0.50), seat_height=(0.42, 0.52),
        seat_thickness=(0.04, 0.08), padding_radius=(0.012, 0.02), p_round_legs=0.8,
        leg_thickness=(0.02, 0.035), backrest_styles=("solid",), backrest_height=(0.35, 0.55),
        backrest_thickness=(0.03, 0.07), backrest_fill=(0.55, 0.95), p_stretchers=0.3, p_armrests=0.5,
    ),
}


def _chair(rng: np.random.Generator, style: str) -> tuple[trimesh.Trimesh, dict, Contacts]:
    s = _CHAIR_STYLES[style]
    p = dict(
        seat_width=_uniform(rng, *s["seat_width"]),
        seat_depth=_uniform(rng, *s["seat_depth"]),
        seat_height=_uniform(rng, *s["seat_height"]),
        seat_thickness=_uniform(rng, *s["seat_thickness"]),
        padding_radius=_uniform(rng, *s["padding_radius"]),
        leg_shape="round" if _chance(rng, s["p_round_legs"]) else "square",
        leg_thickness=_uniform(rng, *s["leg_thickness"]),
        leg_inset=_uniform(rng, 0.005, 0.03),
        leg_splay=_uniform(rng, 0.0, 0.035),
        stretchers=_chance(rng, s["p_stretchers"]),
        stretcher_height=_uniform(rng, 0.12, 0.22),
        backrest_style=_pick(rng, s["backrest_styles"]),
        backrest_height=_uniform(rng, *s["backrest_height"]),
        backrest_thickness=_uniform(rng, *s["backrest_thickness"]),
        backrest_tilt=_uniform(rng, 0.02, 0.22),
        backrest_fill=_uniform(rng, *s["backrest_fill"]),
        rail_height=_uniform(rng, 0.04, 0.08),
        slat_count=int(rng.integers(3, 6)),
        armrests=_chance(rng, s["p_armrests"]),
        armrest_height=_uniform(rng, 0.18, 0.26),
        armrest_width=_uniform(rng, 0.04, 0.07),
    )
    w, d, h, t = p["seat_width"], p["seat_depth"], p["seat_height"], p["seat_thickness"]
    lt, inset, bh, bt = p["leg_thickness"], p["leg_inset"], p["backrest_height"], p["backrest_thickness"]
    pad = p["padding_radius"]
    leg_x, leg_y = w / 2 - inset - lt / 2, d / 2 - inset - lt / 2

    parts = [_rounded_box([-w / 2, -d / 2, h - t], [w / 2, d / 2, h], pad, min(pad, 0.4 * t))]
    legs, segments = _splayed_legs(_four_corners(leg_x, leg_y), h - t / 2, p["leg_splay"], lt, p["leg_shape"])
    parts += legs
    if p["stretchers"]:
        parts += _leg_rails(segments, p["stretcher_height"], 0.6 * lt)

    # The backrest is built upright in its own frame (origin on the seat top above the back
    # legs, local z along the backrest) and then tilted back about X.
    back = translation_matrix([0.0, leg_y, h]) @ rotation_matrix(-p["backrest_tilt"], [1.0, 0.0, 0.0])
    post_x = leg_x  # the back legs go on up as the backrest posts
    local = [_strut([sx * post_x, 0.0, -t / 2], [sx * post_x, 0.0, bh], lt, p["leg_shape"]) for sx in (-1.0, 1.0)]
    panel_x = post_x + lt / 2
    if p["backrest_style"] == "solid":
        bottom = bh * (1.0 - p["backrest_fill"])
        local.append(_rounded_box([-panel_x, -bt / 2, bottom], [panel_x, bt / 2, bh], min(pad, 0.4 * bt)))
    else:
        rail_h = p["rail_height"]
        rail_x = post_x - lt / 2 + _EMBED
        if p["backrest_style"] == "slats":
            low = 0.12 * bh
            local.append(_box([-rail_x, -bt / 2, bh - rail_h], [rail_x, bt / 2, bh]))
            local.append(_box([-rail_x, -bt / 2, low], [rail_x, bt / 2, low + 0.6 * rail_h]))
            slat_w = (2 * rail_x) / (2 * p["slat_count"] + 1)
            for i in range(p["slat_count"]):
                x0 = -rail_x + slat_w * (2 * i + 1)
                local.append(_box([x0, -bt / 4, low], [x0 + slat_w, bt / 4, bh - rail_h + _EMBED]))
        else:  # ladder: horizontal rails over the upper part
            rails = p["slat_count"] - 1
            for i in range(rails):
                top = bh - i * (0.6 * bh / rails)
                local.append(_box([-rail_x, -bt / 2, top - rail_h], [rail_x, bt / 2, top]))
    parts += _transformed(back, local)

    contacts = {
        "seat": _point(0.0, 0.0, h),
        "backrest": _apply(back, [0.0, -bt / 2, 2.0 / 3.0 * bh]),
        "top": _apply(back, [0.0, 0.0, bh]),
        "left_grip": _apply(back, [-post_x, 0.0, bh]),
        "right_grip": _apply(back, [post_x, 0.0, bh]),
    }
    if p["armrests"]:
        aw, ah = p["armrest_width"], p["armrest_height"]
        inner = leg_x - lt / 2
        y_back = leg_y + ah * np.sin(p["backrest_tilt"]) + lt / 2
        y_front = -d / 2 + 0.03
        for side, name in ((-1.0, "left_armrest"), (1.0, "right_armrest")):
            x0, x1 = sorted((side * inner, side * (inner + aw)))
            parts.append(_rounded_box([x0, y_front, h + ah - 0.025], [x1, y_back, h + ah], 0.008))
            x_mid = (x0 + x1) / 2
            y_post = y_front + 0.03
            parts.append(_strut([x_mid, y_post, h - t / 2], [x_mid, y_post, h + ah - 0.01], lt, p["leg_shape"]))
            contacts[name] = _point(x_mid, (y_front + y_back) / 2, h + ah)
    return _solid(parts), p, contacts


def _stool(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        seat_shape=_pick(rng, ("round", "square")),
        seat_size=_uniform(rng, 0.28, 0.38),
        seat_thickness=_uniform(rng, 0.025, 0.05),
        seat_height=_uniform(rng, 0.40, 0.55),
        leg_shape=_pick(rng, ("round", "square")),
        leg_thickness=_uniform(rng, 0.022, 0.04),
        leg_inset=_uniform(rng, 0.01, 0.04),
        leg_splay=_uniform(rng, 0.0, 0.06),
        rails=_chance(rng, 0.6),
        rail_height=_uniform(rng, 0.12, 0.22),
    )
    size, t, h, lt = p["seat_size"], p["seat_thickness"], p["seat_height"], p["leg_thickness"]
    if p["seat_shape"] == "round":
        seat = _disc(size / 2, h - t, h)
        # Legs on the diagonals, like the square seat's, so the stool keeps its 4-fold symmetry.
        leg_offset = (size / 2 - p["leg_inset"] - lt / 2) / np.sqrt(2.0)
    else:
        seat = _rounded_box([-size / 2, -size / 2, h - t], [size / 2, size / 2, h], 0.01, 0.005)
        leg_offset = size / 2 - p["leg_inset"] - lt / 2
    legs, segments = _splayed_legs(_four_corners(leg_offset, leg_offset), h - t / 2, p["leg_splay"], lt, p["leg_shape"])
    parts = [seat, *legs]
    if p["rails"]:
        parts += _leg_rails(segments, p["rail_height"], 0.7 * lt)
    contacts = {"seat": _point(0.0, 0.0, h), "top": _point(0.0, 0.0, h), **_side_grips(size / 2, 0.0, h - t / 2)}
    return _solid(parts), p, contacts


# ---------------------------------------------------------------- tables


_TABLE_STYLES = {
    # tablesmall: a small side / coffee table; tablesquare: a square dining-height table.
    "tablesmall": dict(top_shapes=("rect", "round"), width=(0.50, 0.80), depth=(0.40, 0.60), height=(0.40, 0.65)),
    "tablesquare": dict(top_shapes=("square",), width=(0.60, 0.90), depth=(0.60, 0.90), height=(0.65, 0.78)),
}


def _table(rng: np.random.Generator, style: str) -> tuple[trimesh.Trimesh, dict, Contacts]:
    s = _TABLE_STYLES[style]
    p = dict(
        top_shape=_pick(rng, s["top_shapes"]),
        width=_uniform(rng, *s["width"]),
        depth=_uniform(rng, *s["depth"]),
        height=_uniform(rng, *s["height"]),
        top_thickness=_uniform(rng, 0.02, 0.05),
        corner_radius=_uniform(rng, 0.0, 0.06),
        leg_style=_pick(rng, ("four", "pedestal")),
        leg_shape=_pick(rng, ("round", "square")),
        leg_thickness=_uniform(rng, 0.03, 0.06),
        leg_inset=_uniform(rng, 0.02, 0.08),
        apron=_chance(rng, 0.5),
        apron_height=_uniform(rng, 0.05, 0.10),
        base_shape=_pick(rng, ("disc", "cross")),
        base_radius=_uniform(rng, 0.18, 0.30),
    )
    if p["top_shape"] != "rect":  # round tops use width as the diameter
        p["depth"] = p["width"]
    if p["top_shape"] == "round" or p["leg_style"] == "pedestal":
        p["apron"] = False  # aprons join four legs under a straight edge
    w, d, h, t = p["width"], p["depth"], p["height"], p["top_thickness"]
    lt = p["leg_thickness"]
    under = h - t + _EMBED

    if p["top_shape"] == "round":
        parts = [_disc(w / 2, h - t, h)]
    else:
        parts = [_rounded_box([-w / 2, -d / 2, h - t], [w / 2, d / 2, h], p["corner_radius"], 0.0)]

    if p["leg_style"] == "four":
        if p["top_shape"] == "round":
            r = (w / 2 - p["leg_inset"] - lt / 2) / np.sqrt(2.0)
            half_x = half_y = r
        else:
            half_x = w / 2 - p["leg_inset"] - lt / 2
            half_y = d / 2 - p["leg_inset"] - lt / 2
        legs, _ = _splayed_legs(_four_corners(half_x, half_y), under, 0.0, lt, p["leg_shape"])
        parts += legs
        if p["apron"]:
            ah = p["apron_height"]
            for sx in (-1.0, 1.0):
                x = sx * half_x
                parts.append(_box([x - 0.01, -half_y, under - ah], [x + 0.01, half_y, under]))
            for sy in (-1.0, 1.0):
                y = sy * half_y
                parts.append(_box([-half_x, y - 0.01, under - ah], [half_x, y + 0.01, under]))
    else:
        column_r = max(lt, 0.035)  # a pedestal is thicker than a leg
        base_r = min(p["base_radius"], 0.45 * min(w, d))
        base_t = 0.03
        parts.append(_disc(column_r, base_t - _EMBED, under, _ROUND_SECTIONS))
        if p["base_shape"] == "disc":
            parts.append(_disc(base_r, 0.0, base_t))
        else:
            parts.append(_box([-base_r, -0.03, 0.0], [base_r, 0.03, base_t + 0.01]))
            parts.append(_box([-0.03, -base_r, 0.0], [0.03, base_r, base_t + 0.01]))

    contacts = {
        "top": _point(0.0, 0.0, h),
        "front_edge": _point(0.0, -d / 2, h),
        **_side_grips(w / 2, 0.0, h - t / 2),
    }
    return _solid(parts), p, contacts


# ---------------------------------------------------------------- boxes


# (width x, depth y, height z) ranges in metres, after BEHAVE's names: boxlong is long along X.
_BOX_SIZES = {
    "boxlarge": ((0.50, 0.65), (0.38, 0.50), (0.38, 0.55)),
    "boxlong": ((0.70, 0.95), (0.18, 0.28), (0.15, 0.25)),
    "boxmedium": ((0.38, 0.50), (0.28, 0.38), (0.25, 0.38)),
    "boxsmall": ((0.28, 0.36), (0.20, 0.28), (0.15, 0.25)),
    "boxtiny": ((0.15, 0.24), (0.12, 0.18), (0.08, 0.15)),
}


def _cardboard_box(rng: np.random.Generator, size: str) -> tuple[trimesh.Trimesh, dict, Contacts]:
    (w_range, d_range, h_range) = _BOX_SIZES[size]
    w, d, h = _uniform(rng, *w_range), _uniform(rng, *d_range), _uniform(rng, *h_range)
    p = dict(
        width=w,
        depth=d,
        height=h,
        edge_radius=min(_uniform(rng, 0.002, 0.012), 0.1 * min(w, d, h)),
        # a telescoping lid (shoebox style) over the top 15-30 % of a third of the boxes
        lid_height=_uniform(rng, 0.15, 0.30) * h if _chance(rng, 0.35) else 0.0,
        lid_overhang=_uniform(rng, 0.003, 0.008),
        # hand holes need a side that is deep and tall enough to cut into
        hand_holes=_chance(rng, 0.4) and h >= 0.15 and d >= 0.18,
        hand_hole_width=_uniform(rng, 0.08, 0.12),
        hand_hole_height=_uniform(rng, 0.025, 0.04),
    )
    lid_h = p["lid_height"]
    parts = _lidded_box(w, d, h, p["edge_radius"], lid_h, p["lid_overhang"])
    grip_z = h / 2
    cavities = []
    if p["hand_holes"]:
        hole_r = p["hand_hole_height"] / 2
        grip_z = 0.75 * (h - lid_h)  # in the upper part of the base, below any lid
        slot = p["hand_hole_width"] - 2 * hole_r
        base_half_width = w / 2 - (p["lid_overhang"] if lid_h > 0 else 0.0)
        for sx in (-1.0, 1.0):
            x = sx * base_half_width
            cavities += _tube_path([[x, -slot / 2, grip_z], [x, slot / 2, grip_z]], hole_r)
    contacts = {"top": _point(0.0, 0.0, h), **_side_grips(w / 2, 0.0, grip_z)}
    return _solid(parts, cavities), p, contacts


def _toolbox(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    h = _uniform(rng, 0.14, 0.25)
    p = dict(
        width=_uniform(rng, 0.35, 0.55),
        depth=_uniform(rng, 0.17, 0.26),
        height=h,
        edge_radius=_uniform(rng, 0.003, 0.012),
        lid_height=_uniform(rng, 0.2, 0.4) * h,
        lid_overhang=_uniform(rng, 0.002, 0.006),
        handle_style=_pick(rng, ("bar", "arch")),
        handle_length=_uniform(rng, 0.45, 0.75),
        handle_height=_uniform(rng, 0.035, 0.07),
        handle_thickness=_uniform(rng, 0.015, 0.025),
        latches=_chance(rng, 0.7),
    )
    w, d = p["width"], p["depth"]
    parts = _lidded_box(w, d, h, p["edge_radius"], p["lid_height"], p["lid_overhang"])
    half_l, hh, ht = p["handle_length"] * w / 2, p["handle_height"], p["handle_thickness"]
    grip_z = h + hh
    if p["handle_style"] == "bar":
        for sx in (-1.0, 1.0):
            parts.append(_strut([sx * half_l, 0.0, h - _EMBED], [sx * half_l, 0.0, grip_z + ht / 2], ht, "square"))
        parts.append(_strut([-half_l, 0.0, grip_z], [half_l, 0.0, grip_z], ht))
    else:
        parts += _arched_handle(half_l, 0.0, h - ht / 2, grip_z, ht / 2)
    if p["latches"]:
        seam = h - p["lid_height"]
        for sx in (-1.0, 1.0):
            x = sx * 0.3 * w
            parts.append(_box([x - 0.015, -d / 2 - 0.008, seam - 0.02], [x + 0.015, -d / 2 + 0.004, seam + 0.015]))
    contacts = {"top": _point(0.0, 0.0, h), "handle": _point(0.0, 0.0, grip_z), **_side_grips(w / 2, 0.0, h / 2)}
    return _solid(parts), p, contacts


# ---------------------------------------------------------------- balls


def _seam_groove(
    radius: float, width: float, depth: float, axis: Sequence[float], angle: float, side: float
) -> trimesh.Trimesh:
    """A torus that cuts a groove `width` wide and `depth` deep along a circle on the sphere.

    The circle lies at `angle` from `axis` (pi/2: a great circle), on the `side` (+1/-1) of it.
    """
    # Tube centre pushed out by c so that the tube cuts exactly width x depth at the surface.
    c = ((width / 2) ** 2 - depth**2) / (2 * depth)
    minor = c + depth
    reach = radius + c
    torus = creation.torus(reach * np.sin(angle), minor, major_sections=_DISC_SECTIONS, minor_sections=6)
    align = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], axis)
    align[:3, 3] = side * reach * np.cos(angle) * np.asarray(axis, dtype=np.float64)
    return torus.apply_transform(align)


def _basketball(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        radius=_uniform(rng, 0.113, 0.123),  # sizes 6 to 7
        seam_width=_uniform(rng, 0.004, 0.008),
        seam_depth=_uniform(rng, 0.0015, 0.003),
        curved_seam_angle=_uniform(rng, 0.75, 0.95),
    )
    r = p["radius"]
    ball = creation.icosphere(subdivisions=3, radius=r)
    groove = partial(_seam_groove, r, p["seam_width"], p["seam_depth"])
    seams = [groove([0, 0, 1], np.pi / 2, 1.0), groove([0, 1, 0], np.pi / 2, 1.0)]
    seams += [groove([1, 0, 0], p["curved_seam_angle"], side) for side in (-1.0, 1.0)]
    mesh = _solid([ball], seams).apply_translation([0.0, 0.0, r])
    contacts = {"top": _point(0.0, 0.0, 2 * r), **_side_grips(r, 0.0, r)}
    return mesh, p, contacts


def _yogaball(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(radius=_uniform(rng, 0.275, 0.375), squash=_uniform(rng, 0.94, 1.0))
    r, half_h = p["radius"], p["radius"] * p["squash"]
    mesh = creation.icosphere(subdivisions=3, radius=1.0)
    mesh.apply_scale([r, r, half_h]).apply_translation([0.0, 0.0, half_h])
    contacts = {"top": _point(0.0, 0.0, 2 * half_h), **_side_grips(r, 0.0, half_h)}
    return mesh, p, contacts


# ---------------------------------------------------------------- bags


def _backpack(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        width=_uniform(rng, 0.26, 0.34),
        depth=_uniform(rng, 0.12, 0.20),
        height=_uniform(rng, 0.38, 0.50),
        corner_radius=_uniform(rng, 0.03, 0.055),
        pocket=_chance(rng, 0.75),
        pocket_width=_uniform(rng, 0.6, 0.85),
        pocket_height=_uniform(rng, 0.3, 0.55),
        pocket_depth=_uniform(rng, 0.03, 0.07),
        strap_spacing=_uniform(rng, 0.10, 0.16),
        strap_bulge=_uniform(rng, 0.03, 0.07),
        strap_radius=_uniform(rng, 0.008, 0.014),
        handle_height=_uniform(rng, 0.03, 0.06),
    )
    w, d, h, r = p["width"], p["depth"], p["height"], p["corner_radius"]
    parts = [_rounded_box([-w / 2, -d / 2, 0.0], [w / 2, d / 2, h], r)]
    if p["pocket"]:  # on the outer side, +Y, away from the wearer
        pw, ph, pd = p["pocket_width"] * w, p["pocket_height"] * h, p["pocket_depth"]
        pocket_radius = min(0.02, pd / 2 - 0.002)
        parts.append(_rounded_box([-pw / 2, d / 2 - 0.02, 0.05], [pw / 2, d / 2 + pd, 0.05 + ph], pocket_radius))
    bulge, sr = p["strap_bulge"], p["strap_radius"]
    back = -d / 2 + sr  # strap ends sink into the back so the union joins them
    contacts = {}
    for side, name in ((-1.0, "left_strap"), (1.0, "right_strap")):
        x = side * p["strap_spacing"] / 2
        upper = _point(x, -d / 2 - bulge, 0.72 * h)
        parts += _tube_path([[x, back, 0.88 * h], upper, [x, -d / 2 - 0.8 * bulge, 0.3 * h], [x, back, 0.08 * h]], sr)
        contacts[name] = upper
    y_handle, hh = -d / 2 + max(r, 0.04), p["handle_height"]
    parts += _arched_handle(0.04, y_handle, h - 0.01, h + hh, 0.007)
    contacts |= {"handle": _point(0.0, y_handle, h + hh), "top": _point(0.0, 0.0, h), **_side_grips(w / 2, 0.0, h / 2)}
    return _solid(parts), p, contacts


def _suitcase(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        width=_uniform(rng, 0.36, 0.50),
        depth=_uniform(rng, 0.20, 0.28),
        height=_uniform(rng, 0.50, 0.72),
        corner_radius=_uniform(rng, 0.015, 0.05),
        wheel_count=int(rng.choice([2, 4])),
        wheel_radius=_uniform(rng, 0.025, 0.04),
        handle_extension=_uniform(rng, 0.0, 0.45),
        handle_spacing=_uniform(rng, 0.5, 0.75),
        top_handle=_chance(rng, 0.8),
    )
    w, d, h, r, wr = p["width"], p["depth"], p["height"], p["corner_radius"], p["wheel_radius"]
    bottom = 1.6 * wr  # wheels sink 0.4 wr into the body
    parts = [_rounded_box([-w / 2, -d / 2, bottom], [w / 2, d / 2, h], r)]
    wheel_ys = [d / 2 - wr - 0.01] + ([-d / 2 + wr + 0.01] if p["wheel_count"] == 4 else [])
    for sx in (-1.0, 1.0):
        for y in wheel_ys:
            x = sx * (w / 2 - 0.04)
            parts.append(_strut([x - 0.011, y, wr], [x + 0.011, y, wr], 2 * wr))
    # Telescopic handle at the back (+Y): two rods out of the top and a grip bar.
    half_s, y_rod, grip_z = p["handle_spacing"] * w / 2, d / 2 - 0.03, h + p["handle_extension"] + 0.015
    for sx in (-1.0, 1.0):
        parts.append(_box([sx * half_s - 0.008, y_rod - 0.012, h - 0.02], [sx * half_s + 0.008, y_rod + 0.012, grip_z]))
    parts.append(_strut([-half_s - 0.01, y_rod, grip_z], [half_s + 0.01, y_rod, grip_z], 0.03))
    contacts = {"top": _point(0.0, 0.0, h), "handle": _point(0.0, y_rod, grip_z), **_side_grips(w / 2, 0.0, 0.6 * h)}
    if p["top_handle"]:
        parts += _arched_handle(0.07, 0.0, h - 0.005, h + 0.03, 0.01)
        contacts["top_handle"] = _point(0.0, 0.0, h + 0.03)
    return _solid(parts), p, contacts


# ---------------------------------------------------------------- desk


def _monitor(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        screen_width=_uniform(rng, 0.45, 0.65),
        screen_aspect=_uniform(rng, 0.55, 0.65),
        screen_thickness=_uniform(rng, 0.012, 0.025),
        screen_tilt=_uniform(rng, 0.0, 0.15),
        screen_elevation=_uniform(rng, 0.06, 0.16),
        housing_depth=_uniform(rng, 0.02, 0.06),
        housing_fraction=_uniform(rng, 0.5, 0.8),
        neck_shape=_pick(rng, ("bar", "round")),
        neck_width=_uniform(rng, 0.03, 0.08),
        neck_depth=_uniform(rng, 0.015, 0.03),
        base_shape=_pick(rng, ("disc", "plate")),
        base_width=_uniform(rng, 0.16, 0.26),
        base_depth=_uniform(rng, 0.13, 0.20),
        base_thickness=_uniform(rng, 0.008, 0.02),
    )
    sw, st = p["screen_width"], p["screen_thickness"]
    sh = sw * p["screen_aspect"]
    hw, hd = sw * p["housing_fraction"], p["housing_depth"]
    # Screen built upright with its bottom edge at z = 0, then tilted back about the mount.
    housing_z = (sh * (0.5 - p["housing_fraction"] / 2), sh * (0.5 + p["housing_fraction"] / 2))
    local = [
        _rounded_box([-sw / 2, -st / 2, 0.0], [sw / 2, st / 2, sh], 0.004),
        _rounded_box(
            [-hw / 2, st / 2 - _EMBED, housing_z[0]], [hw / 2, st / 2 + hd, housing_z[1]], min(0.015, hd / 2 - 0.001)
        ),
    ]
    mount_local = _point(0.0, st / 2 + hd, 0.45 * sh)
    mount_z = p["screen_elevation"] + 0.45 * sh
    screen = (
        translation_matrix([0.0, 0.0, mount_z])
        @ rotation_matrix(-p["screen_tilt"], [1.0, 0.0, 0.0])
        @ translation_matrix(-mount_local)
    )
    parts = _transformed(screen, local)
    nw, nd, bt = p["neck_width"], p["neck_depth"], p["base_thickness"]
    if p["neck_shape"] == "bar":
        parts.append(_box([-nw / 2, -_EMBED, bt - _EMBED], [nw / 2, nd, mount_z + 0.03]))
    else:
        y_neck = nw / 2 - _EMBED
        parts.append(_strut([0.0, y_neck, bt - _EMBED], [0.0, y_neck, mount_z + 0.03], nw))
    bw, bd = p["base_width"], p["base_depth"]
    if p["base_shape"] == "disc":
        parts.append(_disc(1.0, 0.0, bt).apply_scale([bw / 2, bd / 2, 1.0]))  # an elliptic foot
    else:
        parts.append(_rounded_box([-bw / 2, -bd / 2, 0.0], [bw / 2, bd / 2, bt], 0.01, 0.0))
    contacts = {
        "screen": _apply(screen, [0.0, -st / 2, sh / 2]),
        "top": _apply(screen, [0.0, 0.0, sh]),
        "left_grip": _apply(screen, [-sw / 2, 0.0, sh / 2]),
        "right_grip": _apply(screen, [sw / 2, 0.0, sh / 2]),
    }
    return _solid(parts), p, contacts


def _keyboard(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    numpad = _chance(rng, 0.5)
    front_height = _uniform(rng, 0.012, 0.02)
    p = dict(
        width=_uniform(rng, 0.42, 0.47) if numpad else _uniform(rng, 0.29, 0.36),
        depth=_uniform(rng, 0.12, 0.16),
        front_height=front_height,
        back_height=front_height + _uniform(rng, 0.004, 0.02),
        numpad=numpad,
        rows=int(rng.integers(5, 7)),
        key_pitch=_uniform(rng, 0.017, 0.0195),
        key_fill=_uniform(rng, 0.72, 0.86),
        key_height=_uniform(rng, 0.003, 0.008),
        margin=_uniform(rng, 0.006, 0.015),
    )
    w, d, fh, bh = p["width"], p["depth"], p["front_height"], p["back_height"]
    pitch, margin, kh = p["key_pitch"], p["margin"], p["key_height"]
    key = pitch * p["key_fill"]
    slab = _hull([[x, y, z] for x in (-w / 2, w / 2) for y, top in ((-d / 2, fh), (d / 2, bh)) for z in (0.0, top)])

    def surface(y: float) -> float:  # height of the sloping top at y
        return fh + (bh - fh) * (y + d / 2) / d

    cols = int((w - 2 * margin) / pitch)
    rows = min(p["rows"], int((d - 2 * margin) / pitch))
    x_left = -(cols * pitch) / 2
    y_front = -(rows * pitch) / 2
    main_cols = cols - 5 if numpad else cols  # numpad: 4 columns after one empty column
    keys = []
    for row in range(rows):
        cy = y_front + (row + 0.5) * pitch
        z0, z1 = surface(cy - key / 2) - _EMBED, surface(cy) + kh
        spans = [(c, c + 1) for c in range(cols) if not (numpad and c == main_cols)]
        if row == 0:  # the space bar replaces the middle keys of the front row
            lo, hi = 3, main_cols - 4
            spans = [s for s in spans if not lo <= s[0] < hi] + [(lo, hi)]
        for c0, c1 in spans:
            x0 = x_left + c0 * pitch + (pitch - key) / 2
            x1 = x_left + c1 * pitch - (pitch - key) / 2
            keys.append(_box([x0, cy - key / 2, z0], [x1, cy + key / 2, z1]))
    # The keys are disjoint, so one concatenated mesh is a valid solid: one union instead of ~100.
    mesh = _solid([slab, trimesh.util.concatenate(keys)])
    home_y = y_front + (min(2, rows - 1) + 0.5) * pitch
    home_z = surface(home_y) + kh
    contacts = {
        "top": _point(0.0, 0.0, surface(0.0) + kh),
        "left_hand": _point(x_left + 4.75 * pitch, home_y, home_z),
        "right_hand": _point(x_left + 7.75 * pitch, home_y, home_z),
        **_side_grips(w / 2, 0.0, surface(0.0) / 2),
    }
    return mesh, p, contacts


# ---------------------------------------------------------------- open containers


def _trashbin(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    bottom_radius = _uniform(rng, 0.11, 0.16)
    p = dict(
        bottom_radius=bottom_radius,
        top_radius=bottom_radius * _uniform(rng, 1.0, 1.25),
        height=_uniform(rng, 0.30, 0.50),
        wall=_uniform(rng, 0.006, 0.012),
        bottom_thickness=_uniform(rng, 0.008, 0.015),
        lip=_chance(rng, 0.6),
        lip_width=_uniform(rng, 0.008, 0.02),
        lip_height=_uniform(rng, 0.01, 0.025),
    )
    rb, rt, h, wall, bt = p["bottom_radius"], p["top_radius"], p["height"], p["wall"], p["bottom_thickness"]

    def outer(z: float) -> float:  # outer radius of the tapered wall at height z
        return rb + (rt - rb) * z / h

    # Cross-section (radius, z), counter-clockwise from the axis: outside up, rim, inside down.
    profile = [(0.0, 0.0), (rb, 0.0)]
    if p["lip"]:
        lz = h - p["lip_height"]
        profile += [(outer(lz), lz), (rt + p["lip_width"], lz), (rt + p["lip_width"], h)]
    else:
        profile += [(rt, h)]
    profile += [(rt - wall, h), (outer(bt) - wall, bt), (0.0, bt)]
    mesh = creation.revolve(np.array(profile), sections=_DISC_SECTIONS)
    rim = rt + (p["lip_width"] if p["lip"] else 0.0)
    contacts = {"top": _point(0.0, 0.0, h), "cavity": _point(0.0, 0.0, (bt + h) / 2), **_side_grips(rim, 0.0, h)}
    return mesh, p, contacts


def _plasticcontainer(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        width=_uniform(rng, 0.35, 0.60),
        depth=_uniform(rng, 0.25, 0.42),
        height=_uniform(rng, 0.15, 0.38),
        taper=_uniform(rng, 0.0, 0.03),
        corner_radius=_uniform(rng, 0.01, 0.04),
        wall=_uniform(rng, 0.005, 0.01),
        bottom_thickness=_uniform(rng, 0.006, 0.012),
        lip=_chance(rng, 0.7),
        lip_width=_uniform(rng, 0.008, 0.02),
        lip_height=_uniform(rng, 0.008, 0.02),
    )
    w, d, h, taper, r = p["width"], p["depth"], p["height"], p["taper"], p["corner_radius"]
    wall, bt = p["wall"], p["bottom_thickness"]
    parts = [_rounded_box([-w / 2, -d / 2, 0.0], [w / 2, d / 2, h], r, 0.0, bottom_inset=taper)]
    rim = w / 2
    if p["lip"]:
        lw = p["lip_width"]
        lip_lo, lip_hi = [-w / 2 - lw, -d / 2 - lw, h - p["lip_height"]], [w / 2 + lw, d / 2 + lw, h]
        parts.append(_rounded_box(lip_lo, lip_hi, r + lw, 0.0))
        rim += lw
    # The cavity runs past the top so the difference opens it; its walls stay parallel to the
    # outer ones, so its inset grows with its height.
    top = h + 0.01
    cavity = _rounded_box(
        [-w / 2 + wall, -d / 2 + wall, bt],
        [w / 2 - wall + taper * (top - h) / h, d / 2 - wall + taper * (top - h) / h, top],
        max(r - wall, 0.002),
        0.0,
        bottom_inset=taper * (top - bt) / h,
    )
    contacts = {"top": _point(0.0, 0.0, h), "cavity": _point(0.0, 0.0, (bt + h) / 2), **_side_grips(rim, 0.0, h)}
    return _solid(parts, [cavity]), p, contacts


# ---------------------------------------------------------------- mat


def _yogamat(rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict, Contacts]:
    p = dict(
        form="rolled" if _chance(rng, 0.6) else "flat",
        width=_uniform(rng, 0.60, 0.68),
        length=_uniform(rng, 1.70, 1.85),
        thickness=_uniform(rng, 0.004, 0.008),
    )
    w, length, t = p["width"], p["length"], p["thickness"]
    if p["form"] == "flat":
        p["corner_radius"] = _uniform(rng, 0.0, 0.03)
        mesh = _rounded_box([-w / 2, -length / 2, 0.0], [w / 2, length / 2, t], p["corner_radius"], 0.0)
        grips = _side_grips(w / 2 - 0.03, -length / 2 + 0.05, t)
        return mesh, p, {"top": _point(0.0, 0.0, t), **grips}
    p |= dict(core_radius=_uniform(rng, 0.012, 0.03), bands=_chance(rng, 0.5), band_offset=_uniform(rng, 0.2, 0.35))
    rc = p["core_radius"]
    # Rolled up, the mat's side area length x thickness fills the ring between core and outside.
    R = float(np.sqrt(length * t / np.pi + rc**2))
    p["outer_radius"] = R
    along_x = rotation_matrix(np.pi / 2, [0.0, 1.0, 0.0])
    along_x[:3, 3] = [0.0, 0.0, R]
    parts = [creation.annulus(rc, R, height=w, sections=_DISC_SECTIONS, transform=along_x)]
    if p["bands"]:
        for sx in (-1.0, 1.0):
            band = along_x.copy()
            band[0, 3] = sx * p["band_offset"] * w
            parts.append(creation.annulus(R - 0.004, R + 0.003, height=0.02, sections=_DISC_SECTIONS, transform=band))
    return _solid(parts), p, {"top": _point(0.0, 0.0, 2 * R), **_side_grips(0.3 * w, 0.0, 2 * R)}


# ---------------------------------------------------------------- API

_BUILDERS: dict[str, Builder] = {
    "backpack": _backpack,
    "basketball": _basketball,
    **{name: partial(_cardboard_box, size=name) for name in _BOX_SIZES},
    **{name: partial(_chair, style=name) for name in _CHAIR_STYLES},
    "keyboard": _keyboard,
    "monitor": _monitor,
    "plasticcontainer": _plasticcontainer,
    "stool": _stool,
    "suitcase": _suitcase,
    **{name: partial(_table, style=name) for name in _TABLE_STYLES},
    "toolbox": _toolbox,
    "trashbin": _trashbin,
    "yogaball": _yogaball,
    "yogamat": _yogamat,
}
assert set(_BUILDERS) == set(CATEGORY_NAMES), "every category needs exactly one builder"


def make_object(category: str, rng: np.random.Generator) -> tuple[trimesh.Trimesh, dict]:
    """A random object of `category` and its parameters (see the module docstring).

    The mesh is watertight, in metres, in the canonical frame (Z up, front -Y, centred on its
    AABB centre). All randomness comes from `rng`: the same generator state gives the same
    mesh, vertex for vertex.
    """
    try:
        build = _BUILDERS[category]
    except KeyError:
        known = ", ".join(CATEGORY_NAMES)
        raise KeyError(f"no procedural generator for category {category!r}; known: {known}") from None
    mesh, params, contacts = build(rng)
    centre = mesh.bounds.mean(axis=0)
    mesh.apply_translation(-centre)
    params = {
        "category": category,
        **params,
        "contacts": {name: (point - centre).tolist() for name, point in contacts.items()},
    }
    return mesh, params


def contact_regions(category: str, mesh: trimesh.Trimesh, params: dict) -> dict[str, np.ndarray]:
    """Named contact points (3,) float64 of an object from make_object, in its canonical frame.

    The names per category are in the module docstring. Raises ValueError when `params` is
    not of `category` or `mesh` has been moved out of the canonical frame (its AABB centre is
    no longer the origin), since the points would then be wrong.
    """
    if params.get("category") != category:
        raise ValueError(f"params describe a {params.get('category')!r}, not a {category!r}")
    if not np.allclose(mesh.bounds.mean(axis=0), 0.0, atol=1e-6):
        raise ValueError(f"{category} mesh is not in its canonical frame: AABB centre {mesh.bounds.mean(axis=0)} != 0")
    return {name: np.asarray(point, dtype=np.float64) for name, point in params["contacts"].items()}
