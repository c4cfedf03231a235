"""How a synthetic frame looks: the materials, lights and background it is rendered with, and the
sensor effects applied to the rendered image (the dataset stage's ``appearance``).

Two modes (APPEARANCES):

- ``plain``: one material per mesh (render.sample_material: a colour with plain, checker or stripes),
  one white directional light with white ambient (render.sample_light), render's own backdrop of
  tonal blobs, no sensor effects.
- ``varied``: a distribution wide enough that a network cannot learn one look. 1-3 lights of
  random direction, warm to cool white colour with a mild tint and strength, each with its shadow,
  and ambient of random colour and strength; floors and objects in random colours with plain,
  checker, stripes (both at a random orientation), oriented bands or value noise at several
  scales; bodies with a skin tone of the Monk scale and clothes (an upper and a lower garment of
  their own colour and pattern, sleeves and legs of random length, shoes), assigned per face
  from the identity-pose body (``body_layout``); backgrounds of a gradient under blobs, value noise,
  stripes or checker in random colours; and camera effects on the final 8-bit image: blur (Gaussian
  or motion), Gaussian or Poisson noise, white-balance, gain and gamma jitter, JPEG re-encoding,
  each with its probability.

Every draw comes from the frame's generator, so a frame is a function of its seed. The sensor
effects change the image only: the masks and depth come from the ray cast.

Frames as in render.py: world Z up, metres; images (H, W, 3) RGB.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .render import Light, Material, lerp_matrix, sample_light, sample_material

APPEARANCES = ("plain", "varied")

# The Monk Skin Tone Scale (Google, 2022): ten sRGB swatches from lightest to darkest; a skin tone
# is drawn uniformly along the piecewise-linear path through them.
MONK_SKIN_TONES = np.array([
    [0xF6, 0xED, 0xE4], [0xF3, 0xE7, 0xDB], [0xF7, 0xEA, 0xD0], [0xEA, 0xDA, 0xBA], [0xD7, 0xBD, 0x96],
    [0xA0, 0x7E, 0x56], [0x82, 0x5C, 0x43], [0x60, 0x41, 0x34], [0x3A, 0x31, 0x2A], [0x29, 0x24, 0x20],
]) / 255.0

# Colour of a light, from warm (about 2700 K) to cool (about 7500 K) white, as RGB factors.
_WARM_WHITE = np.array([1.0, 0.80, 0.60])
_COOL_WHITE = np.array([0.80, 0.88, 1.0])

# Body parts of body_layout, and the regions of a body's RegionMaterial (sample_body_material).
HEAD, TORSO, ARM, HAND, LEG, FOOT = range(6)
SKIN, UPPER, LOWER, SHOES = range(4)


# --- materials ------------------------------------------------------------------------------------

def _hash01(ix: np.ndarray, iy: np.ndarray, iz: np.ndarray, seed: int) -> np.ndarray:
    """Lattice values in [0, 1) of integer coordinates (arrays of one shape, int64), a hash of the
    coordinates and ``seed`` (so the same point of a surface gets the same value whatever else is
    drawn)."""
    with np.errstate(over="ignore"):
        h = (ix.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
             ^ iy.astype(np.uint64) * np.uint64(0xC2B2AE3D27D4EB4F)
             ^ iz.astype(np.uint64) * np.uint64(0x165667B19E3779F9)
             ^ np.uint64(seed & 0xFFFFFFFF) * np.uint64(0x27D4EB2F165667C5))
        h ^= h >> np.uint64(31)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(29)
    return (h >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def value_noise(points: np.ndarray, seed: int, octaves: int = 3) -> np.ndarray:
    """Fractal value noise at 3D points: octaves of a lattice of random values (unit spacing at
    the first octave, halved at each next one, amplitude halved), interpolated with a smoothstep.

    Args:
        points: (n, 3) float64 coordinates in lattice units (world metres / period).
        seed: the lattice's values.
        octaves: >= 1.

    Returns:
        (n,) float64 in [0, 1].
    """
    total = np.zeros(len(points))
    weight = 0.0
    for octave in range(octaves):
        p = points * (2.0 ** octave)
        base = np.floor(p)
        f = p - base
        f = f * f * (3.0 - 2.0 * f)
        i = base.astype(np.int64)
        layer = np.zeros(len(points))
        for dx in (0, 1):
            wx = f[:, 0] if dx else 1.0 - f[:, 0]
            for dy in (0, 1):
                wy = f[:, 1] if dy else 1.0 - f[:, 1]
                for dz in (0, 1):
                    wz = f[:, 2] if dz else 1.0 - f[:, 2]
                    layer += wx * wy * wz * _hash01(i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz, seed + octave)
        amplitude = 0.5 ** octave
        total += amplitude * layer
        weight += amplitude
    return total / weight


@dataclass(frozen=True)
class NoiseMaterial:
    """Two colours mixed by fractal value noise in world space (``value_noise``): mottled
    surfaces, stone, fabric, worn paint.

    colour, pattern_colour: RGB in [0, 1]; period: the first octave's lattice spacing, metres;
    contrast: how far the mix reaches from 0.5, 1 spans the two colours.
    """

    colour: tuple[float, float, float]
    pattern_colour: tuple[float, float, float]
    period: float
    seed: int
    octaves: int = 3
    contrast: float = 1.0

    def albedo(self, points: np.ndarray, normals: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) float64 RGB at (n, 3) world points (normals and faces unused)."""
        noise = value_noise(points / self.period, self.seed, self.octaves)
        mix = np.clip(0.5 + self.contrast * 1.6 * (noise - 0.5), 0.0, 1.0)[:, None]
        return np.asarray(self.colour) * (1.0 - mix) + np.asarray(self.pattern_colour) * mix


@dataclass(frozen=True)
class BandsMaterial:
    """Parallel bands across space, of width ``period`` metres, along a unit world ``direction``
    (any direction: diagonal stripes on walls, rings round a cylinder), alternating two colours."""

    colour: tuple[float, float, float]
    pattern_colour: tuple[float, float, float]
    period: float
    direction: tuple[float, float, float]

    def albedo(self, points: np.ndarray, normals: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) float64 RGB at (n, 3) world points (normals and faces unused)."""
        mix = (np.floor(points @ np.asarray(self.direction) / self.period) % 2)[:, None]
        return np.asarray(self.colour) * (1.0 - mix) + np.asarray(self.pattern_colour) * mix


@dataclass(frozen=True)
class TurnedMaterial:
    """A material whose pattern is turned by ``angle`` radians about the world vertical (checker
    and stripes off the world axes); the floor stays in its plane."""

    material: Material
    angle: float

    def albedo(self, points: np.ndarray, normals: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) float64 RGB at (n, 3) world points and unit normals."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return self.material.albedo(points @ R, normals @ R)


@dataclass(frozen=True, eq=False)
class RegionMaterial:
    """A material per region of a mesh's faces (a body's skin and clothes).

    face_region: (F,) int region of each face of the mesh; materials: one per region index.
    """

    face_region: np.ndarray
    materials: tuple = field(default_factory=tuple)

    def albedo(self, points: np.ndarray, normals: np.ndarray, faces: np.ndarray | None = None) -> np.ndarray:
        """(n, 3) float64 RGB at (n, 3) world points and unit normals on (n,) faces."""
        if faces is None:
            raise ValueError("RegionMaterial needs the faces hit")
        region = self.face_region[faces]
        out = np.empty((len(points), 3))
        for r, material in enumerate(self.materials):
            sel = np.flatnonzero(region == r)
            if sel.size:
                out[sel] = material.albedo(points[sel], normals[sel], faces[sel])
        return out


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    """(3,) RGB in [0, 1]: a hue, saturation and value drawn so that greys, pastels, dark and
    saturated colours all occur."""
    hue = rng.uniform(0.0, 1.0)
    saturation = rng.uniform(0.0, 1.0) ** 1.5
    value = rng.uniform(0.12, 0.95)
    k = (np.array([5.0, 3.0, 1.0]) + hue * 6.0) % 6.0
    return value * (1.0 - saturation * np.clip(np.minimum(k, 4.0 - k), 0.0, 1.0))


def sample_pattern_material(rng: np.random.Generator, period_range: tuple[float, float]):
    """A random material of the varied mode: a random colour, and with probability 0.8 a pattern
    (checker or stripes turned about the vertical, oriented bands, value noise) in a second colour,
    a tone of the first or a colour of its own; the period uniform in ``period_range`` metres."""
    colour = _random_colour(rng)
    if rng.random() < 0.5:
        pattern_colour = np.clip(colour * rng.uniform(0.3, 1.7), 0.0, 1.0)
    else:
        pattern_colour = _random_colour(rng)
    period = rng.uniform(*period_range)
    kind = str(rng.choice(["plain", "checker", "stripes", "bands", "noise"], p=[0.2, 0.2, 0.2, 0.15, 0.25]))
    c, pc = tuple(float(x) for x in colour), tuple(float(x) for x in pattern_colour)
    if kind == "plain":
        return Material(colour=c)
    if kind in ("checker", "stripes"):
        return TurnedMaterial(Material(c, kind, pc, period), rng.uniform(0.0, np.pi))
    if kind == "bands":
        direction = rng.normal(size=3)
        return BandsMaterial(c, pc, period, tuple(float(x) for x in direction / np.linalg.norm(direction)))
    return NoiseMaterial(c, pc, period * 2.0, int(rng.integers(2**31)), int(rng.integers(1, 5)),
                         rng.uniform(0.4, 1.0))


def skin_tone(rng: np.random.Generator) -> np.ndarray:
    """(3,) sRGB in [0, 1]: a point drawn uniformly along the Monk scale, with a small jitter."""
    t = rng.uniform(0.0, len(MONK_SKIN_TONES) - 1.0)
    i = min(int(t), len(MONK_SKIN_TONES) - 2)
    tone = MONK_SKIN_TONES[i] * (1.0 - (t - i)) + MONK_SKIN_TONES[i + 1] * (t - i)
    return np.clip(tone * rng.uniform(0.92, 1.05, 3), 0.0, 1.0)


# --- bodies ---------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class BodyLayout:
    """Where each face of a body mesh lies on the body, from its identity pose (one topology, so
    one layout serves every phenotype and pose).

    part: (F,) int8, HEAD, TORSO, ARM, HAND, LEG or FOOT.
    progress: (F,) float64 in [0, 1], how far down its limb a face lies (ARM: shoulder 0 to wrist
        1; LEG: hip joint 0 to ankle 1; 0 elsewhere): where sleeves and trouser legs end.
    """

    part: np.ndarray
    progress: np.ndarray


def body_layout(vertices: np.ndarray, faces: np.ndarray, groups: dict[str, np.ndarray],
                joints: dict[str, np.ndarray]) -> BodyLayout:
    """The layout of a body from its identity pose (standing, Z up).

    Args:
        vertices: (V, 3) float world vertices of the identity pose, metres.
        faces: (F, 3) int vertex indices.
        groups: vertex index arrays 'arms' (from the shoulders down, hands included), 'left_hand',
            'right_hand', 'left_foot', 'right_foot' (AnnyBody.vertex_groups).
        joints: (3,) positions of 'neck01', 'upperarm01.L/R' (shoulders), 'wrist.L/R',
            'upperleg01.L' (a hip joint) and 'foot.L' (an ankle), metres.

    Returns:
        BodyLayout. A vertex is a foot, a hand or an arm by its group; of the rest, above the neck
        joint the head, below the waist (a fifth of the way from the hip joints up to the neck)
        a leg, between them the torso. A face takes the part of its first vertex and the mean
        progress of its three.
    """
    vertices = np.asarray(vertices, np.float64)
    z = vertices[:, 2]
    hip, neck, ankle = joints["upperleg01.L"][2], joints["neck01"][2], joints["foot.L"][2]
    waist = hip + 0.2 * (neck - hip)
    part = np.where(z >= neck, HEAD, np.where(z < waist, LEG, TORSO)).astype(np.int8)
    progress = np.zeros(len(vertices))
    legs = part == LEG
    progress[legs] = np.clip((hip - z[legs]) / (hip - ankle), 0.0, 1.0)
    arms = np.asarray(groups["arms"])
    part[arms] = ARM
    for side in ("L", "R"):
        shoulder, wrist = joints[f"upperarm01.{side}"], joints[f"wrist.{side}"]
        this_side = arms[np.sign(vertices[arms, 0]) == np.sign(shoulder[0])]
        axis = wrist - shoulder
        progress[this_side] = np.clip((vertices[this_side] - shoulder) @ axis / (axis @ axis), 0.0, 1.0)
    for name in ("left_hand", "right_hand"):
        part[groups[name]] = HAND
    for name in ("left_foot", "right_foot"):
        part[groups[name]] = FOOT
    faces = np.asarray(faces)
    return BodyLayout(part=part[faces[:, 0]], progress=progress[faces].mean(axis=1))


def sample_body_material(rng: np.random.Generator, layout: BodyLayout) -> RegionMaterial:
    """Skin and clothes for one body: a skin tone (``skin_tone``) on the head, the hands and what
    the clothes leave bare; an upper garment over the torso and the arms down to a sleeve length
    (sleeveless, short or long), a lower garment over the legs down to a leg length (shorts,
    knee-length or long; with probability 0.1 the upper garment's material, a dress or overall), each
    its own colour and pattern (``sample_pattern_material`` at clothing scale); shoes, or bare feet
    with probability 0.1."""
    skin = skin_tone(rng)
    skin_material = NoiseMaterial(tuple(skin), tuple(skin * rng.uniform(0.8, 0.95, 3)), 0.04,
                                  int(rng.integers(2**31)), 2, 0.5)
    sleeve = rng.choice([0.12, rng.uniform(0.3, 0.5), 1.01], p=[0.15, 0.35, 0.5])
    leg = rng.choice([rng.uniform(0.3, 0.45), rng.uniform(0.5, 0.65), 1.01], p=[0.2, 0.1, 0.7])
    upper = sample_pattern_material(rng, (0.015, 0.12))
    lower = upper if rng.random() < 0.1 else sample_pattern_material(rng, (0.02, 0.15))
    shoes = Material(colour=tuple(float(x) for x in _random_colour(rng) * rng.uniform(0.2, 1.0)))
    barefoot = rng.random() < 0.1

    region = np.full(len(layout.part), SKIN, np.int8)
    region[layout.part == TORSO] = UPPER
    region[(layout.part == ARM) & (layout.progress <= sleeve)] = UPPER
    region[(layout.part == LEG) & (layout.progress <= leg)] = LOWER
    region[layout.part == FOOT] = SKIN if barefoot else SHOES
    return RegionMaterial(region, (skin_material, upper, lower, shoes))


# --- lights and backgrounds -----------------------------------------------------------------------

def sample_lights(rng: np.random.Generator, elevation_range: tuple[float, float] = (25.0, 75.0)) -> tuple[Light, ...]:
    """1 to 3 directional lights of the varied mode, each casting its shadow: azimuth uniform,
    elevation uniform in ``elevation_range`` degrees; colour a warm to cool white with a mild tint
    (factors scaled to a mean of 1); a key light of strength 0.4-0.85 and fill lights of 0.1-0.4.
    The first light carries the ambient: strength 0.1-0.4, white tinted towards a random colour by
    up to 35 %. Strengths are scaled down together where ambient plus lights pass 1.5."""
    n = int(rng.integers(1, 4))
    lights = []
    for k in range(n):
        azimuth = rng.uniform(0.0, 2.0 * np.pi)
        elevation = rng.uniform(np.deg2rad(elevation_range[0]), np.deg2rad(elevation_range[1]))
        direction = (np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation))
        t = rng.uniform(0.0, 1.0)
        colour = (_WARM_WHITE * (1.0 - t) + _COOL_WHITE * t) * (1.0 + rng.normal(0.0, 0.04, 3))
        colour = colour / colour.mean()
        intensity = rng.uniform(0.4, 0.85) if k == 0 else rng.uniform(0.1, 0.4)
        lights.append([direction, intensity, colour])
    ambient = rng.uniform(0.1, 0.4)
    tint = rng.uniform(0.0, 0.35)
    hue = _random_colour(rng)
    ambient_colour = (1.0 - tint) + tint * hue / max(hue.mean(), 0.05)
    ambient_colour = ambient_colour / ambient_colour.mean()
    scale = min(1.0, 1.5 / (ambient + sum(l[1] for l in lights)))
    return tuple(
        Light(direction=tuple(float(x) for x in direction), intensity=float(intensity * scale),
              ambient=float(ambient * scale) if k == 0 else 0.0, colour=tuple(float(x) for x in colour),
              ambient_colour=tuple(float(x) for x in ambient_colour) if k == 0 else (1.0, 1.0, 1.0))
        for k, (direction, intensity, colour) in enumerate(lights))


def _noise_image(rng: np.random.Generator, height: int, width: int, rows: int) -> np.ndarray:
    """(H, W) float64 in [0, 1]: a ``rows`` x ``rows * 4 // 3 + 1`` grid of uniform values,
    bilinearly interpolated."""
    grid = rng.random((rows, rows * 4 // 3 + 1))
    return lerp_matrix(height, grid.shape[0]) @ grid @ lerp_matrix(width, grid.shape[1]).T


def sample_background(rng: np.random.Generator, height: int, width: int, cells: int = 5) -> np.ndarray:
    """(H, W, 3) float32 backdrop of the varied mode, roughly in [0, 1] (render clips): a gradient
    between two random colours at a random angle under one or two layers, each one of
    - tonal blobs (render's: a grid of ``cells`` to 3 ``cells`` rows of colour offsets),
    - fractal value noise (2-5 octaves from 2-6 rows up) mixing in a random colour,
    - stripes or a checker of random period (3-40 px) and orientation in a random colour,
    and fine grain."""
    ends = np.stack([_random_colour(rng), _random_colour(rng)])
    angle = rng.uniform(0.0, 2.0 * np.pi)
    y = np.linspace(0.0, 1.0, height)[:, None]
    x = np.linspace(0.0, 1.0, width)[None, :]
    ramp = x * np.cos(angle) + y * np.sin(angle)
    ramp = (ramp - ramp.min()) / max(ramp.max() - ramp.min(), 1e-12)
    image = ends[0] + ramp[..., None] * (ends[1] - ends[0])
    for _ in range(int(rng.integers(1, 3))):
        kind = str(rng.choice(["blobs", "noise", "stripes", "checker"], p=[0.3, 0.35, 0.2, 0.15]))
        if kind == "blobs":
            rows = int(rng.integers(cells, 3 * cells + 1))
            blobs = rng.normal(0.0, rng.uniform(0.05, 0.2), (rows, rows + 1, 3))
            image = image + np.einsum("hi,ijc,wj->hwc", lerp_matrix(height, rows), blobs,
                                      lerp_matrix(width, rows + 1), optimize=True)
            continue
        if kind == "noise":
            octaves, rows = int(rng.integers(2, 6)), int(rng.integers(2, 7))
            mask = sum(0.5 ** o * _noise_image(rng, height, width, rows * 2 ** o) for o in range(octaves))
            mask = mask / sum(0.5 ** o for o in range(octaves))
            mask = np.clip(0.5 + rng.uniform(1.0, 3.0) * (mask - 0.5), 0.0, 1.0)
        else:
            period = rng.uniform(3.0, 40.0)
            theta = rng.uniform(0.0, np.pi)
            u = np.arange(width)[None, :] * np.cos(theta) + np.arange(height)[:, None] * np.sin(theta)
            mask = np.floor(u / period) % 2
            if kind == "checker":
                v = -np.arange(width)[None, :] * np.sin(theta) + np.arange(height)[:, None] * np.cos(theta)
                mask = (mask + np.floor(v / period)) % 2
        strength = rng.uniform(0.3, 1.0)
        image = image + (strength * mask)[..., None] * (_random_colour(rng) - image)
    image = image + (rng.random((height, width, 3)) - 0.5) * 0.07
    return image.astype(np.float32)


# --- one frame's look -----------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Look:
    """What a frame is rendered with: the human's, the object's and the floor's materials, the
    lights (render's ``light``) and the background ((H, W, 3) float, or None: render draws its
    own)."""

    human: object
    object: object
    floor: object
    lights: Light | tuple[Light, ...]
    background: np.ndarray | None


def sample_look(rng: np.random.Generator, mode: str, size: tuple[int, int],
                light_elevation: tuple[float, float] = (25.0, 75.0), background_cells: int = 5,
                layout: BodyLayout | None = None) -> Look:
    """A frame's look in ``mode`` (APPEARANCES), drawn from ``rng``.

    ``plain`` draws exactly what the generator drew before the modes existed, in the same order
    (three render.sample_material, then render.sample_light; render then draws its backdrop), so its
    frames keep their bytes. ``varied`` needs the body's ``layout`` (``body_layout``); ``size`` is
    (W, H) pixels; ``background_cells`` the fewest rows of its blob layers.
    """
    if mode == "plain":
        human, obj = sample_material(rng), sample_material(rng)
        floor = sample_material(rng, period_range=(0.3, 1.0))
        return Look(human, obj, floor, sample_light(rng, elevation_range=light_elevation), None)
    if mode != "varied":
        raise ValueError(f"unknown appearance {mode!r}: one of {', '.join(APPEARANCES)}")
    if layout is None:
        raise ValueError("appearance varied needs the body's layout")
    human = sample_body_material(rng, layout)
    obj = sample_pattern_material(rng, (0.03, 0.3))
    floor = sample_pattern_material(rng, (0.2, 1.2))
    lights = sample_lights(rng, light_elevation)
    width, height = size
    return Look(human, obj, floor, lights, sample_background(rng, height, width, background_cells))


# --- the camera -----------------------------------------------------------------------------------

def _motion_kernel(length: int, angle: float) -> np.ndarray:
    """(length, length) float32 kernel averaging along a line of ``length`` pixels at ``angle``
    radians through the centre."""
    kernel = np.zeros((length, length), np.float32)
    c = (length - 1) / 2.0
    for s in np.linspace(-c, c, 4 * length):
        kernel[int(round(c + s * np.sin(angle))), int(round(c + s * np.cos(angle)))] += 1.0
    return kernel / kernel.sum()


def apply_sensor(image: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A camera's imperfections on a rendered frame, in the order a camera makes them, each with
    its probability:

    - blur (0.35): Gaussian (sigma 0.3-1.1 px), or one time in three a motion blur (3-7 px at a
      random angle);
    - noise (0.5): Gaussian (std 1-8 levels of 255) or Poisson shot noise (30-400 photons at
      white);
    - colour (0.7): white-balance gains (log-normal, std 0.07 per channel), a gain (std 0.15) and a
      gamma (std 0.12);
    - JPEG re-encoding (0.5) at a quality of 30-95 (cv2.imencode, 4:2:0 chroma).

    Args:
        image: (H, W, 3) uint8 RGB.
        rng: the frame's generator.

    Returns:
        (H, W, 3) uint8 RGB.
    """
    import cv2

    x = image.astype(np.float32) / np.float32(255.0)
    if rng.random() < 0.35:
        if rng.random() < 1.0 / 3.0:
            kernel = _motion_kernel(int(rng.integers(1, 4)) * 2 + 1, rng.uniform(0.0, np.pi))
            x = cv2.filter2D(x, -1, kernel, borderType=cv2.BORDER_REFLECT)
        else:
            x = cv2.GaussianBlur(x, (0, 0), rng.uniform(0.3, 1.1), borderType=cv2.BORDER_REFLECT)
    if rng.random() < 0.5:
        if rng.random() < 0.5:
            x = x + rng.normal(0.0, rng.uniform(1.0, 8.0) / 255.0, x.shape).astype(np.float32)
        else:
            photons = rng.uniform(30.0, 400.0)
            x = (rng.poisson(np.clip(x, 0.0, 1.0) * photons) / photons).astype(np.float32)
    if rng.random() < 0.7:
        gains = np.exp(rng.normal(0.0, 0.07, 3)) * np.exp(rng.normal(0.0, 0.15))
        gamma = np.exp(rng.normal(0.0, 0.12))
        x = np.clip(x * gains.astype(np.float32), 0.0, 1.0) ** np.float32(gamma)
    out = (np.clip(x, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if rng.random() < 0.5:
        quality = int(rng.integers(30, 96))
        ok, data = cv2.imencode(".jpg", np.ascontiguousarray(out[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            raise RuntimeError("cv2 could not encode a JPEG")
        out = np.ascontiguousarray(cv2.imdecode(data, cv2.IMREAD_COLOR)[..., ::-1])
    return out
