"""A folder of the user's own photos (JPEG or PNG) as frames of the test split: the image and
its intrinsics K, nothing else (no ground truth).

Intrinsics, first found wins (:func:`photo_intrinsics`):

1. ``intrinsics.json`` beside the photos: ``{"fx", "fy", "cx", "cy"}`` in pixels of the photo
   as shown (EXIF orientation applied), for every photo, or ``{"<file name>": {"fx", ...}, ...}`` per photo;
2. the EXIF 35 mm-equivalent focal length (``FocalLengthIn35mmFilm``, which phones write):
   f_px = f_35mm x (image diagonal in pixels) / 43.27 mm, the principal point at the centre;
3. DEFAULT_FOCAL_35MM, a phone's main camera.

A photo is centre-cropped to the dataset's aspect (4:3) and resized to its size, and K follows
(geometry/camera.py's pixel-centre convention), so the networks see what they were trained
on: a crop, not a stretch. EXIF orientation is applied (as a phone shows the photo), K read
for the photo as shown.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from hoi_pipeline.data.schema import FRAME_FIELDS
from hoi_pipeline.geometry.camera import intrinsics_matrix, resize_intrinsics

SUFFIXES = (".jpg", ".jpeg", ".png")
"""File suffixes read as photos (any case)."""

INTRINSICS_FILE = "intrinsics.json"

DEFAULT_FOCAL_35MM = 26.0
"""35 mm-equivalent focal length, mm, of a photo with neither intrinsics.json nor EXIF: the
main camera of most phones (about 69 degrees across the longer side)."""

FULL_FRAME_DIAGONAL_MM = math.hypot(36.0, 24.0)  # 43.27 mm: what "35 mm equivalent" refers to
_EXIF_FOCAL_35MM = 0xA405  # FocalLengthIn35mmFilm, in the Exif IFD
_EXIF_IFD = 0x8769

PRESENT = frozenset({"image", "K", "R_cw", "t_cw"})
"""Fields a photo frame has; R_cw, t_cw are the identity (the world is the camera frame)."""
ABSENT = frozenset(f.name for f in FRAME_FIELDS) - PRESENT


class PhotoFormatError(ValueError):
    """A photo or intrinsics.json is unreadable or malformed; the message starts with its path."""


def read_photo_item(item: tuple) -> dict:
    """:func:`read_photo` of ``item = (path, size)``, as the dataset stage maps it."""
    path, size = item
    return read_photo(path, size)


class Intrinsics(NamedTuple):
    """K (3, 3) float64 pixels of the photo as shown, and where it came from: 'intrinsics.json',
    'exif' or 'default'."""

    K: np.ndarray
    source: str


def list_photos(folder) -> list[Path]:
    """The photos in ``folder`` (not its subfolders), sorted by name.

    Raises:
        PhotoFormatError: the folder is missing or holds no photo.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise PhotoFormatError(f"{folder}: not a folder of photos")
    photos = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SUFFIXES
                    and not p.name.startswith("."))
    if not photos:
        raise PhotoFormatError(f"{folder}: no photos ({', '.join(SUFFIXES)})")
    return photos


def _json_intrinsics(path: Path, name: str) -> np.ndarray | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise PhotoFormatError(f"{path}: not valid JSON ({error})") from None
    entry = data.get(name, data) if isinstance(data, dict) else None
    if isinstance(data, dict) and name not in data and "fx" not in data:
        return None  # per-photo entries that do not list this photo
    try:
        values = [float(entry[key]) for key in ("fx", "fy", "cx", "cy")]
    except (KeyError, TypeError, ValueError):
        raise PhotoFormatError(f"{path}: expected fx, fy, cx, cy (pixels) for {name}, or for every photo") from None
    if not all(math.isfinite(v) for v in values) or values[0] <= 0 or values[1] <= 0:
        raise PhotoFormatError(f"{path}: fx, fy must be finite and > 0, cx, cy finite ({name})")
    return intrinsics_matrix(*values)


def exif_focal_35mm(path: Path) -> float | None:
    """The EXIF 35 mm-equivalent focal length in mm, or None where the file has none."""
    from PIL import Image

    try:
        with Image.open(path) as image:
            exif = image.getexif()
    except OSError:
        return None
    value = exif.get_ifd(_EXIF_IFD).get(_EXIF_FOCAL_35MM) or exif.get(_EXIF_FOCAL_35MM)
    try:
        focal = float(value)
    except (TypeError, ValueError):
        return None
    return focal if focal > 0 else None


def photo_intrinsics(path: Path, size: tuple[int, int]) -> Intrinsics:
    """K of a photo of ``size`` (W, H) pixels as shown (module docstring for the order)."""
    path = Path(path)
    K = _json_intrinsics(path.parent / INTRINSICS_FILE, path.name)
    if K is not None:
        return Intrinsics(K, INTRINSICS_FILE)
    focal, source = exif_focal_35mm(path), "exif"
    if focal is None:
        focal, source = DEFAULT_FOCAL_35MM, "default"
    w, h = size
    f = focal * math.hypot(w, h) / FULL_FRAME_DIAGONAL_MM
    return Intrinsics(intrinsics_matrix(f, f, (w - 1) / 2.0, (h - 1) / 2.0), source)


def crop_to_aspect(size: tuple[int, int], aspect: float) -> tuple[int, int, int, int]:
    """The centred (x0, y0, w, h) pixel rectangle of aspect W / H = ``aspect`` in an image of
    ``size`` (W, H), as large as fits."""
    w, h = size
    if w / h > aspect:
        cw, ch = round(h * aspect), h
    else:
        cw, ch = w, round(w / aspect)
    return (w - cw) // 2, (h - ch) // 2, cw, ch


def read_photo(path, size: tuple[int, int]) -> dict:
    """One photo as a frame: ``image`` (H, W, 3) uint8 RGB at ``size`` (W, H), ``K`` (3, 3)
    float32 at that size, ``R_cw`` identity, ``t_cw`` zero, float32 (the fields PRESENT).

    Raises:
        PhotoFormatError: the file is not a readable image.
    """
    import cv2

    path = Path(path)
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)  # applies the EXIF orientation
    if bgr is None:
        raise PhotoFormatError(f"{path}: not a readable image")
    shown = (bgr.shape[1], bgr.shape[0])
    K, _ = photo_intrinsics(path, shown)
    x0, y0, cw, ch = crop_to_aspect(shown, size[0] / size[1])
    crop = bgr[y0:y0 + ch, x0:x0 + cw]
    K_crop = K.copy()
    K_crop[:2, 2] -= (x0, y0)
    K_out = resize_intrinsics(K_crop, (cw, ch), size)
    image = cv2.cvtColor(cv2.resize(crop, tuple(size), interpolation=cv2.INTER_AREA), cv2.COLOR_BGR2RGB)
    return {"image": image, "K": np.asarray(K_out, np.float32), "R_cw": np.eye(3, dtype=np.float32),
            "t_cw": np.zeros(3, np.float32)}
