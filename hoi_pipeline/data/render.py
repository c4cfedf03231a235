"""Synthetic RGB-D renderer: ray casting a few triangle meshes with embree (through trimesh).

One primary ray per pixel is cast against each mesh of the scene separately. The nearest hit
over meshes gives the image, depth and instance map; the object's own hits, occluders
ignored, are exactly the "object rendered without the human" mask that BEHAVE divides by for
its visibility, so the full object mask costs no extra cast.

Frames (docs/CONVENTIONS.md): world Z up, floor at z = 0, metres; camera OpenCV (x right,
y down, z forward) with x_cam = R_cw @ x_world + t_cw. Pixel [v, u] (row, column) samples the
ray through image point (u, v): pixel centres at integer coordinates, as in OpenCV.
"""

from dataclasses import dataclass
from typing import Literal, Sequence

import numpy as np

# Instance ids in the instance map; further meshes (distractors) take ids from 4 up.
BACKGROUND, HUMAN, OBJECT, FLOOR = 0, 1, 2, 3

# Shadow rays start this far (metres) off the surface along its normal, well above embree's
# float32 error, so that a surface does not shadow itself.
_SHADOW_OFFSET = 1e-3


@dataclass(frozen=True)
class Material:
    """Surface colour, optionally with a procedural pattern mapped triplanarly.

    colour, pattern_colour: RGB in [0, 1].
    pattern: "plain", "checker" or "stripes" (stripes run vertically on vertical faces).
    period: tile / stripe width in metres, measured along the world axes.
    """

    colour: tuple[float, float, float] = (0.6, 0.6, 0.6)
    pattern: Literal["plain", "checker", "stripes"] = "plain"
    pattern_colour: tuple[float, float, float] = (0.2, 0.2, 0.2)
    period: float = 0.25

    def albedo(self, points: np.ndarray, normals: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """Albedo at surface points.

        Args:
            points: (n, 3) float64 world points in metres.
            normals: (n, 3) float64 unit world normals.
            faces: (n,) int64 indices of the faces hit; unused here (a material that varies by face,
                appearance.RegionMaterial, reads them). Any object with this ``albedo`` can be a
                SceneMesh's material.

        Returns:
            (n, 3) float64 RGB in [0, 1].
        """
        colour = np.asarray(self.colour, dtype=np.float64)
        if self.pattern == "plain":
            return np.broadcast_to(colour, points.shape)
        cells = np.floor(points / self.period).astype(np.int64)
        # Triplanar: the pattern is drawn on the three axis planes and blended by how much
        # the surface faces each; dropping the facing axis keeps e.g. the floor at z = 0
        # free of the flicker a 3D pattern would show there.
        planes = ((1, 2), (0, 2), (0, 1))
        if self.pattern == "checker":
            per_plane = [(cells[:, a] + cells[:, b]) % 2 for a, b in planes]
        elif self.pattern == "stripes":
            per_plane = [cells[:, a] % 2 for a, _ in planes]
        else:
            raise ValueError(f"unknown pattern {self.pattern!r}")
        # Weights |n_i|^4 / sum_j |n_j|^4, column by column: numpy is slow along short axes.
        weights = [normals[:, i] ** 2 for i in range(3)]
        weights = [w * w for w in weights]
        mix = sum(w * p for w, p in zip(weights, per_plane)) / sum(weights)
        mix = mix[:, None]
        return colour * (1.0 - mix) + np.asarray(self.pattern_colour) * mix


@dataclass(frozen=True)
class Light:
    """One directional light plus ambient.

    direction: world vector from the surface towards the light (normalised on use).
    intensity: directional contribution on a surface facing the light.
    ambient: constant contribution everywhere, shadows included (with several lights, each
        one's ambient adds: its light bounced around the room).
    colour, ambient_colour: RGB factors of the directional and the ambient contribution (white:
        1, 1, 1).
    """

    direction: tuple[float, float, float] = (0.3, -0.5, 0.8)
    intensity: float = 0.75
    ambient: float = 0.35
    colour: tuple[float, float, float] = (1.0, 1.0, 1.0)
    ambient_colour: tuple[float, float, float] = (1.0, 1.0, 1.0)


class SceneMesh:
    """An immutable triangle mesh with material and instance id, holding its embree BVH.

    Reuse one SceneMesh for every frame its geometry appears in (floor, object): the BVH is
    built once, on the first cast.

    Args:
        vertices: (V, 3) float world coordinates in metres.
        faces: (F, 3) int vertex indices.
        instance_id: its id in the instance map, 1..255 (HUMAN, OBJECT, FLOOR, 4 up).
        material: surface appearance.

    Attributes:
        bounds: (2, 3) float64 world min and max corner, slightly padded.
    """

    def __init__(self, vertices, faces, instance_id: int, material: Material = Material()):
        import trimesh
        # Imported by name so that a missing embreex fails here instead of trimesh falling
        # back silently to its pure-numpy ray tracer (two orders of magnitude slower).
        from trimesh.ray.ray_pyembree import RayMeshIntersector

        if not 0 < instance_id < 256:
            raise ValueError(f"instance_id {instance_id} is outside 1..255")
        self.mesh = trimesh.Trimesh(vertices, faces, process=False)
        self.instance_id = instance_id
        self.material = material
        self.intersector = RayMeshIntersector(self.mesh)
        # Padded so that rounding never culls a ray grazing the mesh's outermost faces.
        lo, hi = self.mesh.bounds
        pad = 1e-6 * (hi - lo).max() + 1e-9
        self.bounds = np.stack([lo - pad, hi + pad])
        # Hit distances come from the hit face's plane n . x = c in float64: embree's own
        # are float32.
        self._plane_normals = np.array(self.mesh.face_normals, dtype=np.float64)
        self._plane_offsets = np.einsum("ij,ij->i", self._plane_normals, self.mesh.triangles[:, 0])

    def first_hit(self, origins: np.ndarray, directions: np.ndarray):
        """Nearest hit of each ray.

        Args:
            origins: (N, 3) float64 world points.
            directions: (N, 3) float64 world directions, any non-zero length.

        Returns:
            t: (N,) float64 ray parameter of the hit (in units of ``directions``), inf on a miss.
            face: (N,) int64 index of the face hit, -1 on a miss.
        """
        t = np.full(len(origins), np.inf)
        face = self.intersector.intersects_first(origins, directions)
        hit = np.flatnonzero(face >= 0)
        n = self._plane_normals[face[hit]]
        with np.errstate(divide="ignore", invalid="ignore"):
            t_hit = self._plane_offsets[face[hit]] - np.einsum("ij,ij->i", origins[hit], n)
            t_hit /= np.einsum("ij,ij->i", directions[hit], n)
        # A degenerate face has no plane: drop it rather than let a nan poison the argmin.
        ok = np.isfinite(t_hit) & (t_hit > 0)
        t[hit[ok]] = t_hit[ok]
        face[hit[~ok]] = -1
        return t, face

    def any_hit(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(N,) bool: whether each ray (origins, directions: (N, 3) float64 world) hits."""
        return self.intersector.intersects_any(origins, directions)

    def normals(self, face: np.ndarray) -> np.ndarray:
        """(n,) face indices -> (n, 3) float64 unit world face normals."""
        return self._plane_normals[face]


@dataclass(frozen=True)
class Render:
    """One rendered frame; all images (H, W). Field names follow hoi_pipeline.data.schema.

    image: (H, W, 3) uint8 RGB.
    depth: (H, W) float32 camera-frame z in metres, 0 where no mesh is hit.
    instance: (H, W) uint8 instance id of the visible mesh, BACKGROUND (0) where none.
    human_mask: (H, W) bool, instance == HUMAN.
    object_mask: (H, W) bool, visible object pixels (instance == OBJECT).
    object_mask_full: (H, W) bool, pixels of the object rendered alone, unoccluded.
    visibility: |object_mask| / |object_mask_full| in [0, 1]; 0 if the full mask is empty.
    """

    image: np.ndarray
    depth: np.ndarray
    instance: np.ndarray
    human_mask: np.ndarray
    object_mask: np.ndarray
    object_mask_full: np.ndarray
    visibility: float


def render(
    meshes: Sequence[SceneMesh],
    K: np.ndarray,
    R_cw: np.ndarray,
    t_cw: np.ndarray,
    rng: np.random.Generator,
    size: tuple[int, int] = (320, 240),
    light: Light | Sequence[Light] = Light(),
    shadows: bool = True,
    background_cells: int = 5,
    background: np.ndarray | None = None,
) -> Render:
    """Ray cast a scene from a pinhole camera.

    Shading is Lambertian (per-mesh albedo, directional lights, ambient) with optional hard
    shadows from one shadow ray per lit pixel and light; rays that miss every mesh show
    ``background``, or when it is None a random one drawn from ``rng`` (its only use, so output
    is a function of the seed).

    Args:
        meshes: scene meshes with distinct instance ids; at most one HUMAN and one OBJECT.
        K: (3, 3) intrinsics in pixels.
        R_cw: (3, 3) rotation world -> camera (OpenCV).
        t_cw: (3,) translation in metres, x_cam = R_cw @ x_world + t_cw.
        rng: source of the background.
        size: (W, H) image size in pixels.
        light: the light, or several (each with its shadow), in world coordinates.
        shadows: cast shadow rays.
        background_cells: rows of the background's grid of tonal blobs (``_background``).
        background: (H, W, 3) float RGB, roughly in [0, 1] (clipped), shown where no mesh is hit;
            None: ``_background`` drawn from ``rng``.

    Returns:
        Render with images of shape (H, W).
    """
    ids = [m.instance_id for m in meshes]
    if not ids:
        raise ValueError("render needs at least one scene mesh")
    if len(set(ids)) != len(ids):
        raise ValueError(f"scene meshes share instance ids: {ids}")
    width, height = size
    K = np.asarray(K, dtype=np.float64)
    R_cw = np.asarray(R_cw, dtype=np.float64)
    t_cw = np.asarray(t_cw, dtype=np.float64)

    # Ray of pixel [v, u]: R_cw^T K^-1 (u, v, 1). Its camera z is 1, so the ray parameter of
    # a hit is its depth z directly.
    to_world = np.linalg.inv(K).T @ R_cw
    u = np.arange(width, dtype=np.float64)[None, :, None]
    v = np.arange(height, dtype=np.float64)[:, None, None]
    directions = u * to_world[0] + v * to_world[1] + to_world[2]  # (H, W, 3)
    eye = -R_cw.T @ t_cw

    # Every mesh sees every ray that can reach it: the nearest over meshes is the image, and
    # each mesh's own hits are its unoccluded mask. Casting only the pixels of the mesh's
    # projected bounds keeps a person or an object from paying for the whole frame.
    t = np.full((len(meshes), height, width), np.inf)
    faces = np.full((len(meshes), height, width), -1, dtype=np.int64)
    for i, mesh in enumerate(meshes):
        window = _window_seeing_box(mesh.bounds, K, R_cw, t_cw, size)
        d = directions[window]
        t_i, f_i = mesh.first_hit(np.broadcast_to(eye, (d.size // 3, 3)), d.reshape(-1, 3))
        t[i][window], faces[i][window] = t_i.reshape(d.shape[:2]), f_i.reshape(d.shape[:2])
    # A running minimum: argmin over a short leading axis is slow in numpy.
    depth, nearest = t[0].copy(), np.zeros((height, width), dtype=np.int64)
    for i in range(1, len(meshes)):
        closer = t[i] < depth
        depth[closer], nearest[closer] = t[i][closer], i
    hit = np.isfinite(depth)
    instance = np.where(hit, np.asarray(ids)[nearest], BACKGROUND).astype(np.uint8)

    if background is None:
        rgb = _background(rng, height, width, background_cells)
    else:
        rgb = np.array(background, dtype=np.float32)
        if rgb.shape != (height, width, 3):
            raise ValueError(f"background of shape {rgb.shape} for an image of {(height, width, 3)}")
    lights = (light,) if isinstance(light, Light) else tuple(light)
    ambient = sum(l.ambient * np.asarray(l.ambient_colour, dtype=np.float64) for l in lights)
    to_lights = [np.asarray(l.direction, dtype=np.float64) for l in lights]
    to_lights = [d / np.linalg.norm(d) for d in to_lights]
    for i, mesh in enumerate(meshes):
        sel = hit & (nearest == i)
        d = directions[sel]
        points = eye + depth[sel][:, None] * d
        normals = mesh.normals(faces[i][sel])
        # Face the camera: shading must not depend on the winding of open meshes (floor).
        normals *= -np.sign(np.einsum("ij,ij->i", normals, d))[:, None]
        shade = np.broadcast_to(ambient, (len(d), 3))
        for l, to_light in zip(lights, to_lights):
            lambert = np.clip(normals @ to_light, 0.0, None)
            if shadows:
                lit = np.flatnonzero(lambert > 0)
                shadow_origins = points[lit] + _SHADOW_OFFSET * normals[lit]
                lambert[lit[_any_hit(meshes, shadow_origins, to_light)]] = 0.0
            shade = shade + (l.intensity * lambert)[:, None] * np.asarray(l.colour, dtype=np.float64)
        rgb[sel] = mesh.material.albedo(points, normals, faces[i][sel]) * shade

    if OBJECT in ids:
        full = np.isfinite(t[ids.index(OBJECT)])
    else:
        full = np.zeros((height, width), dtype=bool)
    visible = instance == OBJECT
    return Render(
        image=(np.clip(rgb, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8),
        depth=np.where(hit, depth, 0.0).astype(np.float32),
        instance=instance,
        human_mask=instance == HUMAN,
        object_mask=visible,
        object_mask_full=full,
        visibility=float(visible.sum() / full.sum()) if full.any() else 0.0,
    )


def _window_seeing_box(box: np.ndarray, K, R_cw, t_cw, size: tuple[int, int]):
    """(row slice, column slice) of the pixels whose rays can meet a world box.

    Args:
        box: (2, 3) world min and max corner in metres; K, R_cw, t_cw, size as in ``render``.

    A box wholly in front of the camera projects inside the rectangle spanned by its eight
    projected corners; one reaching behind the camera can cover any pixel.
    """
    width, height = size
    corners = np.stack(np.meshgrid(*box.T, indexing="ij"), axis=-1).reshape(8, 3)
    cam = corners @ R_cw.T + t_cw
    if np.any(cam[:, 2] <= 0.0):
        return slice(0, height), slice(0, width)
    uv = (cam @ K.T)[:, :2] / cam[:, 2:]
    u0, v0 = np.maximum(np.ceil(uv.min(axis=0)), 0).astype(int)
    u1, v1 = np.minimum(np.floor(uv.max(axis=0)), [width - 1, height - 1]).astype(int)
    # An empty slice (box outside the image) casts nothing.
    return slice(v0, max(v0, v1 + 1)), slice(u0, max(u0, u1 + 1))


def _any_hit(meshes: Sequence[SceneMesh], origins: np.ndarray, direction: np.ndarray):
    """(N,) bool: whether each of N parallel rays (origins (N, 3), one direction (3,), world)
    hits any mesh."""
    blocked = np.zeros(len(origins), dtype=bool)
    for mesh in meshes:
        todo = np.flatnonzero(~blocked)
        # Most shadow rays pass far from a given mesh: a slab test is cheaper than embree.
        todo = todo[_rays_meeting_box(mesh.bounds, origins[todo], direction)]
        blocked[todo] = mesh.any_hit(origins[todo], np.broadcast_to(direction, (todo.size, 3)))
    return blocked


def _rays_meeting_box(box: np.ndarray, origins: np.ndarray, direction: np.ndarray):
    """Indices of the parallel rays (origins (N, 3), direction (3,), world) that meet a (2, 3)
    world box."""
    near = np.zeros(len(origins))
    far = np.full(len(origins), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / direction
        for axis in range(3):
            t_lo = (box[0, axis] - origins[:, axis]) * inv[axis]
            t_hi = (box[1, axis] - origins[:, axis]) * inv[axis]
            # fmin / fmax skip the nan of 0 * inf (a ray lying in the plane of a box face).
            near = np.fmax(near, np.fmin(t_lo, t_hi))
            far = np.fmin(far, np.fmax(t_lo, t_hi))
    return np.flatnonzero(near <= far)


def _background(rng: np.random.Generator, height: int, width: int, cells: int = 5) -> np.ndarray:
    """(H, W, 3) float32 random backdrop, roughly in [0, 1] (the caller clips): a gradient
    between two random colours at a random angle, tonal blobs (a ``cells`` x ``cells + 1`` grid
    of colour offsets, std 0.1, interpolated: 5 gives low-frequency blobs, more a busier
    backdrop) and fine grain, so that a network cannot key the figure out against a flat
    colour."""
    ends = rng.uniform(0.05, 0.95, (2, 3)).astype(np.float32)
    angle = rng.uniform(0.0, 2.0 * np.pi)
    blobs = rng.normal(0.0, 0.1, (cells, cells + 1, 3))
    # Uniform grain (std 0.02) costs a quarter of Gaussian grain and looks the same.
    image = (rng.random((height, width, 3), dtype=np.float32) - np.float32(0.5)) * np.float32(0.07)

    y = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None]
    x = np.linspace(0.0, 1.0, width, dtype=np.float32)[None, :]
    ramp = x * np.float32(np.cos(angle)) + y * np.float32(np.sin(angle))
    ramp = (ramp - ramp.min()) / (ramp.max() - ramp.min())
    image += ends[0]
    image += ramp[..., None] * (ends[1] - ends[0])
    rows, cols = lerp_matrix(height, blobs.shape[0]), lerp_matrix(width, blobs.shape[1])
    image += np.einsum("hi,ijc,wj->hwc", rows, blobs, cols, optimize=True).astype(np.float32)
    return image


def lerp_matrix(n_out: int, n_in: int) -> np.ndarray:
    """(n_out, n_in) weights that linearly resample n_in samples to n_out, ends aligned."""
    x = np.linspace(0.0, n_in - 1.0, n_out)
    lo = np.minimum(np.floor(x).astype(np.int64), n_in - 2)
    w = x - lo
    m = np.zeros((n_out, n_in))
    m[np.arange(n_out), lo] = 1.0 - w
    m[np.arange(n_out), lo + 1] = w
    return m


def sample_light(rng: np.random.Generator, elevation_range: tuple[float, float] = (25.0, 75.0)) -> Light:
    """A random light from above: azimuth uniform, elevation uniform in ``elevation_range``
    (degrees above the horizon)."""
    azimuth = rng.uniform(0.0, 2.0 * np.pi)
    elevation = rng.uniform(np.deg2rad(elevation_range[0]), np.deg2rad(elevation_range[1]))
    direction = (
        np.cos(elevation) * np.cos(azimuth),
        np.cos(elevation) * np.sin(azimuth),
        np.sin(elevation),
    )
    return Light(
        direction=direction, intensity=rng.uniform(0.5, 0.9), ambient=rng.uniform(0.2, 0.45)
    )


def sample_material(
    rng: np.random.Generator,
    patterns: Sequence[str] = ("plain", "checker", "stripes"),
    period_range: tuple[float, float] = (0.05, 0.3),
) -> Material:
    """A random material: uniform colour, a pattern drawn from ``patterns`` in a darker or
    lighter tone of it, and a uniform period in metres (use larger periods for floors)."""
    colour = rng.uniform(0.1, 0.9, 3)
    pattern_colour = np.clip(colour * rng.uniform(0.3, 1.6), 0.0, 1.0)
    return Material(
        colour=tuple(colour),
        pattern=patterns[rng.integers(len(patterns))],
        pattern_colour=tuple(pattern_colour),
        period=rng.uniform(*period_range),
    )
