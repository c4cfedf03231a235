"""Pictures for `hoi inspect`: masks and projected 3D boxes on images, top views of a scene,
SDF slices and training curves.

Images are (H, W, 3) uint8 RGB; colours are RGB tuples. Points and boxes are in the camera
frame (OpenCV, metres). Drawing is done with OpenCV (which expects BGR only when saving).
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

RED, GREEN, BLUE, YELLOW, WHITE = (230, 40, 40), (40, 200, 60), (40, 90, 230), (240, 200, 30), (255, 255, 255)
PALETTE = (BLUE, RED, GREEN, YELLOW, (150, 60, 200), (30, 170, 190), (120, 120, 120))  # one per series of a chart


def overlay_mask(image: np.ndarray, mask: np.ndarray, colour, alpha: float = 0.45) -> np.ndarray:
    """Blend ``colour`` into the pixels of a (H, W) bool mask."""
    out = image.astype(np.float32).copy()
    out[mask] = (1 - alpha) * out[mask] + alpha * np.asarray(colour, np.float32)
    return out.astype(np.uint8)


def draw_box(image: np.ndarray, corners: np.ndarray, K: np.ndarray, colour, thickness: int = 1) -> np.ndarray:
    """Draw the 12 edges of a box given its (8, 3) camera-frame corners (corner order of
    geometry/boxes.py); edges behind the camera are skipped. The front face (-y side) is thicker."""
    import cv2

    from hoi_pipeline.geometry.boxes import BOX_EDGES

    out = image.copy()
    z = corners[:, 2]
    uv = (corners @ np.asarray(K, np.float64).T)[:, :2] / np.maximum(z, 1e-6)[:, None]
    front = {(0, 1), (4, 5), (0, 4), (1, 5)}  # the -y face: the side a person faces the object from
    for a, b in BOX_EDGES:
        if z[a] <= 0.05 or z[b] <= 0.05:
            continue
        pa, pb = tuple(np.round(uv[a]).astype(int)), tuple(np.round(uv[b]).astype(int))
        t = thickness + 1 if (int(a), int(b)) in front else thickness
        cv2.line(out, pa, pb, colour, t, cv2.LINE_AA)
    return out


def top_view(boxes: Sequence[tuple[np.ndarray, tuple]], points: Sequence[tuple[np.ndarray, tuple]] = (),
             size: int = 240, margin: float = 0.5) -> np.ndarray:
    """Bird's-eye view of the camera frame's x-z plane (camera at the bottom centre, z up the image).

    boxes: (corners (8, 3), colour) pairs; points: ((N, 3), colour) pairs drawn as dots.
    """
    import cv2

    allpts = [c for c, _ in boxes] + [p for p, _ in points] + [np.zeros((1, 3))]
    xz = np.concatenate(allpts)[:, [0, 2]]
    lo, hi = xz.min(0) - margin, xz.max(0) + margin
    span = float((hi - lo).max())
    scale = (size - 1) / span
    centre = (lo + hi) / 2

    def px(p):
        x = (p[..., 0] - centre[0]) * scale + size / 2
        y = size / 2 - (p[..., 1] - centre[1]) * scale
        return np.stack([x, y], -1).round().astype(np.int32)

    img = np.full((size, size, 3), 245, np.uint8)
    cam = px(np.zeros(2))
    cv2.circle(img, tuple(int(v) for v in cam), 4, (0, 0, 0), -1)
    for pts, colour in points:
        for q in px(pts[:, [0, 2]]):
            img[np.clip(q[1], 0, size - 1), np.clip(q[0], 0, size - 1)] = colour
    for corners, colour in boxes:
        ring = px(corners[:4][:, [0, 2]])  # bottom face: a polygon seen from above
        cv2.polylines(img, [ring.reshape(-1, 1, 2)], True, colour, 2, cv2.LINE_AA)
        front = px(corners[[0, 1]][:, [0, 2]])
        cv2.line(img, tuple(front[0]), tuple(front[1]), (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, f"top view, {span:.1f} m", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1, cv2.LINE_AA)
    return img


def label(image: np.ndarray, text: str) -> np.ndarray:
    """The image with a line of text in its top-left corner, on a dark band for legibility."""
    import cv2

    out = image.copy()
    cv2.rectangle(out, (0, 0), (min(out.shape[1], 8 + 7 * len(text)), 16), (0, 0, 0), -1)
    cv2.putText(out, text, (4, 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, WHITE, 1, cv2.LINE_AA)
    return out


def side_by_side(images: Sequence[np.ndarray], height: int | None = None) -> np.ndarray:
    """Resize images to one height and concatenate them horizontally."""
    import cv2

    h = height or max(im.shape[0] for im in images)
    resized = [cv2.resize(im, (max(1, round(im.shape[1] * h / im.shape[0])), h), interpolation=cv2.INTER_AREA)
               if im.shape[0] != h else im for im in images]
    return np.concatenate(resized, axis=1)


def line_chart(series: Sequence[tuple[str, np.ndarray, np.ndarray, tuple]], title: str, xlabel: str,
               size: tuple[int, int] = (480, 300)) -> np.ndarray:
    """A line chart of ``(name, x, y, colour)`` series on shared axes (the range of their finite
    values; non-finite points are left out), with the title, the legend and the axis ends written
    on it. For training curves (`hoi inspect train_* --png`)."""
    import cv2

    W, H = size
    m = 44  # margin for the labels
    img = np.full((H, W, 3), 255, np.uint8)
    pts = []
    for name, x, y, colour in series:
        x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
        ok = np.isfinite(x) & np.isfinite(y)
        pts.append((name, x[ok], y[ok], colour))
    xs = np.concatenate([x for _, x, _, _ in pts] + [np.zeros(0)])
    ys = np.concatenate([y for _, _, y, _ in pts] + [np.zeros(0)])
    x0, x1 = (float(xs.min()), float(xs.max())) if xs.size else (0.0, 1.0)
    y0, y1 = (float(ys.min()), float(ys.max())) if ys.size else (0.0, 1.0)
    x1, y1 = max(x1, x0 + 1e-9), max(y1, y0 + 1e-9)

    def px(x, y):
        u = m + (x - x0) / (x1 - x0) * (W - 2 * m)
        v = H - m - (y - y0) / (y1 - y0) * (H - 2 * m)
        return np.stack([u, v], -1).round().astype(np.int32)

    font, black = cv2.FONT_HERSHEY_SIMPLEX, (0, 0, 0)
    cv2.rectangle(img, (m, m), (W - m, H - m), black, 1)
    legend_x = m + 4
    for name, x, y, colour in pts:
        if len(x) == 1:
            cv2.circle(img, tuple(int(v) for v in px(x, y)[0]), 3, colour, -1)
        elif len(x):
            cv2.polylines(img, [px(x, y).reshape(-1, 1, 2)], False, colour, 2, cv2.LINE_AA)
        cv2.putText(img, name, (legend_x, m - 6), font, 0.4, colour, 1, cv2.LINE_AA)
        legend_x += cv2.getTextSize(name, font, 0.4, 1)[0][0] + 12
    cv2.putText(img, title, (4, 14), font, 0.45, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"{y1:.4g}", (2, m + 4), font, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"{y0:.4g}", (2, H - m), font, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"{x0:.4g}", (m, H - m + 16), font, 0.35, black, 1, cv2.LINE_AA)
    cv2.putText(img, f"{xlabel} {x1:.4g}", (W - m - 90, H - m + 16), font, 0.35, black, 1, cv2.LINE_AA)
    return img


def save_charts(path: Path, charts: Sequence[tuple[str, str, Sequence[tuple[str, object, object]]]]) -> None:
    """Write charts side by side: each ``(title, xlabel, [(name, x, y), ...])``, its series in
    :data:`PALETTE` order (:func:`line_chart`)."""
    images = [line_chart([(name, x, y, PALETTE[i % len(PALETTE)]) for i, (name, x, y) in enumerate(series)],
                         title, xlabel) for title, xlabel, series in charts]
    save_png(path, side_by_side(images))


def sdf_slices(grid: np.ndarray, tau: float, size: int = 192) -> np.ndarray:
    """The three central slices of an (R, R, R) SDF grid indexed [x, y, z] (normalised units),
    side by side: x-y (top view), x-z (front) and y-z (side), z up in the last two. Blue inside,
    red outside, white at the surface, saturated at +-tau; the zero level in black."""
    import cv2

    g = np.asarray(grid, np.float32)
    R = g.shape[0]
    panels = []
    for name, plane in (("x-y (top)", g[:, :, R // 2]), ("x-z (front)", g[:, R // 2, :]), ("y-z (side)", g[R // 2, :, :])):
        a = np.flipud(plane.T)  # rows: the second axis, growing upwards
        t = np.clip(a / tau, -1.0, 1.0)[..., None]
        white = np.ones(3, np.float32)
        rgb = np.where(t < 0, white + (-t) * (np.array(BLUE, np.float32) / 255 - white),
                       white + t * (np.array(RED, np.float32) / 255 - white))
        img = cv2.resize((rgb * 255).astype(np.uint8), (size, size), interpolation=cv2.INTER_NEAREST)
        big = cv2.resize(a, (size, size), interpolation=cv2.INTER_LINEAR)
        edge = (np.sign(big[:-1, :]) != np.sign(big[1:, :]))[:, :-1] | (np.sign(big[:, :-1]) != np.sign(big[:, 1:]))[:-1, :]
        img[:-1, :-1][edge] = 0
        panels.append(label(img, name))
    return np.concatenate([np.pad(p, ((0, 0), (0, 4), (0, 0)), constant_values=255) for p in panels], axis=1)


def save_png(path: Path, image: np.ndarray) -> None:
    """Write an RGB image, making its folder. A path that cannot take it (a folder, a suffix
    OpenCV has no writer for, a folder that cannot be made or written) is a PipelineError
    naming the path, which the CLI reports in one line (`hoi inspect --png`)."""
    import cv2

    from hoi_pipeline.engine.errors import PipelineError
    from hoi_pipeline.engine.files import make_folder

    path = Path(path)
    if path.is_dir():
        raise PipelineError(f"{path}: is a folder; name the picture's file (e.g. {path / 'picture.png'})")
    if not cv2.haveImageWriter(str(path)):
        raise PipelineError(f"{path}: no image format for the suffix '{path.suffix}'; name a .png file")
    make_folder(path.parent, path)
    if not cv2.imwrite(str(path), image[..., ::-1]):
        raise PipelineError(f"{path}: could not write the picture (is {path.parent} writable?)")
