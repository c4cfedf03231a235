"""The user's own photos as frames (data/photos.py): intrinsics from intrinsics.json, EXIF or
the default, the crop to 4:3 and the K that follows it."""

import json
import math

import numpy as np
import pytest
from PIL import Image

from hoi_pipeline.data import photos
from hoi_pipeline.geometry.camera import project_points


def write_photo(path, size=(400, 200), exif_focal=None):
    """A photo whose pixel (u, v) holds u in red and v in green (so a crop can be located)."""
    w, h = size
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    rgb = np.stack([u * 255 // (w - 1), v * 255 // (h - 1), np.full_like(u, 90)], -1).astype(np.uint8)
    image = Image.fromarray(rgb)
    exif = Image.Exif()
    if exif_focal is not None:
        exif.get_ifd(0x8769)[0xA405] = exif_focal
    image.save(path, exif=exif, quality=95)
    return path


def test_photos_are_listed_by_name_and_an_empty_folder_is_named(tmp_path):
    for name in ("b.JPG", "a.png", "c.txt", ".hidden.jpg"):
        (tmp_path / name).write_bytes(b"x")
    assert [p.name for p in photos.list_photos(tmp_path)] == ["a.png", "b.JPG"]
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(photos.PhotoFormatError, match=f"{empty}: no photos"):
        photos.list_photos(empty)


def test_intrinsics_come_from_json_then_exif_then_the_default(tmp_path):
    a = write_photo(tmp_path / "a.jpg", exif_focal=52)
    b = write_photo(tmp_path / "b.jpg")
    diag = math.hypot(400, 200)
    K, source = photos.photo_intrinsics(a, (400, 200))
    assert source == "exif"
    assert K[0, 0] == pytest.approx(52 * diag / 43.2666, rel=1e-4)
    assert (K[0, 2], K[1, 2]) == (199.5, 99.5)
    K, source = photos.photo_intrinsics(b, (400, 200))
    assert source == "default" and K[0, 0] == pytest.approx(26 * diag / 43.2666, rel=1e-4)
    (tmp_path / "intrinsics.json").write_text(json.dumps({"a.jpg": {"fx": 300, "fy": 310, "cx": 190, "cy": 95}}))
    K, source = photos.photo_intrinsics(a, (400, 200))
    assert source == "intrinsics.json" and K[1, 1] == 310
    assert photos.photo_intrinsics(b, (400, 200)).source == "default"  # not listed: the next rule
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 300, "fy": 300, "cx": 200}))
    with pytest.raises(photos.PhotoFormatError, match="intrinsics.json: expected fx, fy, cx, cy"):
        photos.photo_intrinsics(a, (400, 200))


def test_a_wide_photo_is_centre_cropped_to_4_3_and_k_follows_the_crop(tmp_path):
    path = write_photo(tmp_path / "wide.jpg", size=(400, 200))
    (tmp_path / "intrinsics.json").write_text(json.dumps({"fx": 300, "fy": 300, "cx": 200, "cy": 100}))
    frame = photos.read_photo(path, (160, 120))
    assert frame["image"].shape == (120, 160, 3) and frame["image"].dtype == np.uint8
    assert photos.crop_to_aspect((400, 200), 4 / 3) == (66, 0, 267, 200)
    # a 3D point seen at photo pixel (250, 120) lands where the crop-and-resize moved that pixel
    K_photo = np.array([[300.0, 0, 200], [0, 300, 100], [0, 0, 1]])
    point = np.linalg.inv(K_photo) @ np.array([250.0, 120.0, 1.0]) * 2.0
    u, v = project_points(point[None], frame["K"].astype(np.float64))[0]
    s = 160 / 267
    assert (u, v) == pytest.approx((s * (250 - 66 + 0.5) - 0.5, (120 / 200) * (120 + 0.5) - 0.5), abs=1e-3)
    # and the pixel there shows the photo's pixel (red = photo u, green = photo v)
    r, g = frame["image"][round(v), round(u), :2].astype(float)
    assert r * 399 / 255 == pytest.approx(250, abs=6) and g * 199 / 255 == pytest.approx(120, abs=6)
    np.testing.assert_array_equal(frame["R_cw"], np.eye(3))


def test_an_unreadable_photo_is_named(tmp_path):
    bad = tmp_path / "bad.jpg"
    bad.write_bytes(b"not an image")
    with pytest.raises(photos.PhotoFormatError, match=f"{bad}: not a readable image"):
        photos.read_photo(bad, (160, 120))


def test_present_and_absent_fields_split_the_schema(tmp_path):
    from hoi_pipeline.data.schema import FRAME_FIELDS

    assert photos.PRESENT.isdisjoint(photos.ABSENT)
    assert photos.PRESENT | photos.ABSENT == {f.name for f in FRAME_FIELDS}
    frame = photos.read_photo(write_photo(tmp_path / "a.jpg"), (160, 120))
    assert set(frame) == photos.PRESENT
