"""The dataset store's schema: one place that names every per-frame field.

Writers (the synthetic generator, the BEHAVE reader) produce one dict per frame with these
keys; the dataset stage writes them to ``<split>/<name>`` arrays of shape (N, *shape). Shapes
with a symbol are filled in per dataset: H, W (image size), V (body vertices), J (main joints).
A field that a source cannot provide is listed in its ``absent`` set and not written (BEHAVE has
no Anny parameters, for example); readers must check ``name in group``.

All 3D quantities are in the camera frame (OpenCV, metres) unless the frame says otherwise.
"""

from __future__ import annotations

from dataclasses import dataclass

SPLITS = ("train", "val", "test")
SPLIT_IDS = {name: i for i, name in enumerate(SPLITS)}
EXTRA_SPLIT = 3  # shapes from an extra corpus: training material for the shape prior only
SHAPE_SPLITS = {**SPLIT_IDS, "extra": EXTRA_SPLIT}  # the split ids of the shapes table, by name


@dataclass(frozen=True)
class Field:
    name: str
    shape: tuple  # per frame; str entries are symbols resolved per dataset
    dtype: str
    units: str
    frame: str
    doc: str


FRAME_FIELDS = (
    Field("image", ("H", "W", 3), "uint8", "sRGB", "image", "RGB image"),
    Field("depth", ("H", "W"), "float32", "m", "camera", "camera-frame z of the first hit; 0 where nothing is hit"),
    Field("human_mask", ("H", "W"), "bool", "1", "image", "pixels where the person is visible"),
    Field("object_mask", ("H", "W"), "bool", "1", "image", "pixels where the object is visible"),
    Field("object_mask_full", ("H", "W"), "bool", "1", "image", "object pixels rendered without occluders"),
    Field("visibility", (), "float32", "1", "-", "|object_mask| / |object_mask_full| (BEHAVE's definition)"),
    Field("K", (3, 3), "float32", "px", "image", "camera intrinsics"),
    Field("R_cw", (3, 3), "float32", "1", "world->camera", "x_cam = R_cw x_world + t_cw"),
    Field("t_cw", (3,), "float32", "m", "world->camera", "x_cam = R_cw x_world + t_cw"),
    Field("category", (), "int16", "1", "-", "object category id (hoi_pipeline.data.categories)"),
    Field("shape_index", (), "int32", "1", "-", "row of the shapes table"),
    Field("object_R", (3, 3), "float32", "1", "object->camera", "v_cam = object_R v_canonical + object_t"),
    Field("object_t", (3,), "float32", "m", "camera", "v_cam = object_R v_canonical + object_t"),
    Field("object_box_center", (3,), "float32", "m", "camera", "object 3D box centre"),
    Field("object_box_dims", (3,), "float32", "m", "box", "object 3D box side lengths along its axes"),
    Field("object_box_R", (3, 3), "float32", "1", "box->camera", "object 3D box rotation"),
    Field("human_box_center", (3,), "float32", "m", "camera", "human 3D box centre"),
    Field("human_box_dims", (3,), "float32", "m", "box", "human 3D box side lengths"),
    Field("human_box_R", (3, 3), "float32", "1", "box->camera", "human 3D box rotation (upright, facing)"),
    Field("human_vertices", ("V", 3), "float32", "m", "camera", "GT body mesh vertices (faces in body/faces)"),
    Field("human_joints", ("J", 3), "float32", "m", "camera", "main body joints (names in attrs)"),
    Field("human_keypoints2d", (23, 2), "float32", "px", "image", "COCO-17 + 6 foot keypoints"),
    Field("human_keypoints3d", (23, 3), "float32", "m", "camera", "COCO-17 + 6 foot keypoints"),
    Field("human_root_R", (3, 3), "float32", "1", "body->world", "Anny root rotation"),
    Field("human_root_t", (3,), "float32", "m", "world", "Anny root translation"),
    Field("human_bone_R", ("J", 3, 3), "float32", "1", "local", "Anny local-ref rotations of the main bones"),
    Field("human_phenotypes", (6,), "float32", "1", "-", "Anny gender, age, muscle, weight, height, proportions"),
    Field("interaction", (), "int8", "1", "-", "interaction kind id (hoi_pipeline.data.categories)"),
)

FIELDS_BY_NAME = {f.name: f for f in FRAME_FIELDS}
ANNY_FIELDS = frozenset({"human_root_R", "human_root_t", "human_bone_R", "human_phenotypes"})


def resolve_shape(field: Field, sizes: dict[str, int]) -> tuple[int, ...]:
    """Per-frame shape with symbols (H, W, V, J) replaced by this dataset's sizes."""
    return tuple(sizes[s] if isinstance(s, str) else s for s in field.shape)


def check_frame(frame: dict, sizes: dict[str, int], absent: frozenset = frozenset(), where: str = "frame") -> None:
    """Raise ValueError naming the field if a frame dict lacks a field, has a wrong shape, or NaNs."""
    import numpy as np

    for f in FRAME_FIELDS:
        if f.name in absent:
            continue
        if f.name not in frame:
            raise ValueError(f"{where}: missing field '{f.name}'")
        value = np.asarray(frame[f.name])
        expected = resolve_shape(f, sizes)
        if value.shape != expected:
            raise ValueError(f"{where}: field '{f.name}' has shape {value.shape}, expected {expected}")
        if value.dtype.kind == "f" and not np.all(np.isfinite(value)):
            raise ValueError(f"{where}: field '{f.name}' has NaN or inf values")
