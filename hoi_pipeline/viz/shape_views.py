"""Pictures of one shape for `hoi inspect`: a mesh from a 3/4 front view and a k^3 code grid's
z-slices (encode's and decode's pictures). Images are (H, W, 3) uint8 RGB."""

from __future__ import annotations

import numpy as np


def _look_at(eye, target) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV world->camera rotation (3, 3) and translation (3,) looking from eye at target, world Z up."""
    z = np.asarray(target, float) - np.asarray(eye, float)
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    return R, -R @ np.asarray(eye, float)


def render_mesh(vertices, faces, colour, radius: float, size: int = 256) -> np.ndarray:
    """A 3/4 front view (from -Y, above) of a mesh centred on the origin, white background.

    Args:
        vertices (V, 3) float, faces (F, 3) int: the mesh, any unit; colour: RGB in [0, 1];
        radius: the radius (the mesh's units) the view frames; size: pixels per side.

    Returns:
        (size, size, 3) uint8.
    """
    from hoi_pipeline.data.render import OBJECT, Light, Material, SceneMesh, render

    fov = np.deg2rad(40.0)
    f = size / 2 / np.tan(fov / 2)
    K = np.array([[f, 0, (size - 1) / 2], [0, f, (size - 1) / 2], [0, 0, 1]])
    d = np.array([0.55, -1.0, 0.6])
    eye = d / np.linalg.norm(d) * radius / np.sin(fov / 2) * 1.05
    R, t = _look_at(eye, np.zeros(3))
    mesh = SceneMesh(vertices, faces, OBJECT, Material(colour=colour))
    out = render([mesh], K, R, t, np.random.default_rng(0), size=(size, size),
                 light=Light(direction=(0.4, -0.6, 0.9), intensity=0.7, ambient=0.35), shadows=False)
    img = out.image.copy()
    img[out.instance == 0] = 255
    return img


def code_grid_image(codes, n_codes: int, cell: int = 12) -> np.ndarray:
    """(k, k, k) codebook indices -> an image of the k z-slices (x across, y up), the colour of a
    cell its code index (golden-ratio hues), ``cell`` pixels per cell."""
    import cv2

    k = codes.shape[0]
    hue = (np.arange(n_codes) * 0.618033988749895 % 1.0 * 179).astype(np.uint8)
    hsv = np.stack([hue, np.full(n_codes, 200, np.uint8), np.full(n_codes, 230, np.uint8)], -1)
    palette = cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]
    cols = 4
    rows = -(-k // cols)
    pad = 6
    side = k * cell
    img = np.full((rows * (side + pad + 14) + pad, cols * (side + pad) + pad, 3), 255, np.uint8)
    for zi in range(k):
        sl = palette[np.clip(codes[:, :, zi], 0, n_codes - 1)]  # (x, y, 3)
        sl = np.transpose(sl, (1, 0, 2))[::-1]  # rows = y (up), columns = x
        sl = np.repeat(np.repeat(sl, cell, 0), cell, 1)
        r, c = divmod(zi, cols)
        y0, x0 = pad + r * (side + pad + 14) + 14, pad + c * (side + pad)
        img[y0:y0 + side, x0:x0 + side] = sl
        cv2.putText(img, f"z{zi}", (x0, y0 - 3), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def caption(img: np.ndarray, text: str) -> np.ndarray:
    """A copy of ``img`` with ``text`` in black in its top-left corner (for white backgrounds,
    where drawing.label's dark band would hide the view)."""
    import cv2

    img = img.copy()
    cv2.putText(img, text, (5, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return img
