"""Reader for the real BEHAVE dataset layout (xiexh20/behave-dataset) into the frame schema.

Camera k1 only (BEHAVE's test protocol). Paths are relative to the BEHAVE root; ``<seq>`` is
``Date0X_SubYY_<obj>[_action]``, ``<frame>`` a ``t*.000`` folder of it:

==========================  =====================================================================
schema field                read from
==========================  =====================================================================
image                       ``<seq>/<frame>/k1.color.{jpg,png}``, resized to ``size`` (area filter)
depth                       ``k1.depth.png`` (uint16 mm, pixel-aligned with colour) -> m, nearest
human_mask                  ``k1.person_mask.{jpg,png}`` > 127 (after an area resize)
object_mask                 ``k1.obj_rend_mask.{jpg,png}`` > 127, else ``k1.obj_mask.{jpg,png}``
object_mask_full            ``k1.obj_rend_full.{jpg,png}`` > 127 if present, else the fitted
                            template ray cast alone (embree) through K; either one OR object_mask
visibility                  |object_mask| / |object_mask_full| at ``size`` (0 if the full is empty)
K                           ``<intrinsic>/1/calibration.json`` colour fx, fy, cx, cy, scaled
                            from its native size (2048 x 1536 unless it says otherwise) to ``size``
R_cw, t_cw                  inverse of ``<config>/1/config.json`` (k1 -> BEHAVE world); identity
                            when the file is absent (BEHAVE's world is k1)
category                    object name = third ``_`` field of ``<seq>``, via categories.category_id
object_R, object_t          ``<fit>/fit01/<fit>_fit.pkl`` (``angle``, ``trans``; ``<fit>`` under
                            behave-dataset's converted name first, see FIT_NAMES) on the template
                            ``objects/<obj>/<obj>_f1000.ply`` (see TEMPLATE_FILES), re-centred
object_box_*                box_from_points of the fitted template vertices with object_R
human_vertices              ``person/fit02/person_fit.ply`` vertices in file order (any topology:
                            SMPL-H's 6890, a scan); with a registration (read_frame_for_store,
                            the dataset stage), the registered Anny body instead (13718)
human_joints                with a registration only: the registered Anny body's MAIN_BONES heads
human_keypoints3d           with a registration only: its COCO-17 + 6 foot keypoints
human_box_*                 upright box around the fit's vertices (see upright_box_rotation); with
                            a registration, its heading is the registered body's (registered_box_rotation)
human_keypoints2d           ``k1.color.json`` OpenPose BODY_25 ``body_joints`` -> COCO-17 + 6 feet;
                            absent when the file is absent. These are DETECTIONS, not ground
                            truth; their scores come as the extra key ``human_keypoints2d_score``
==========================  =====================================================================

Calibration folders (:func:`calibration_folders`). A sequence's ``info.json`` names its
``config`` and ``intrinsic`` folders relative to the sequence folder, as behave-dataset's
SeqInfo reads them; a path that does not exist on this machine (the capture machine's absolute
paths) is re-rooted at the part from its last ``calibs`` component on, under ``<root>/calibs``;
without info.json, or where neither exists, ``calibs/<Date0X>/config`` and ``calibs/intrinsics``.

Body registration. BEHAVE's body fits are SMPL-H meshes, which share no vertex with Anny; the
dataset stage registers Anny to each (human/registration.py: similarity, bones, phenotypes by a
Chamfer fit of the surfaces, :func:`register_block` over consecutive frames of a sequence, each
warm-started from the one before) and stores the registered body, its joints and keypoints in
the synthetic frames' layout (:func:`read_frame_for_store`; :data:`REGISTERED_ABSENT`).

Never provided by :func:`read_frame` (:data:`ALWAYS_ABSENT`): the Anny fields (BEHAVE fits
SMPL-H; a registration gives a similarity with a scale, which Anny's root parameters do not
hold), human_joints and human_keypoints3d without a registration (``person_fit.pkl`` holds
SMPL-H parameters, and no SMPL-H model files are here to evaluate them), shape_index (rows of a shapes table are the dataset stage's to assign:
BEHAVE has one template per category, :func:`read_template`) and interaction (BEHAVE's action
suffixes are not mapped to interaction kinds).

Frames. BEHAVE fits live in its world frame, which is the colour camera k1 (OpenCV, y down),
so for k1 R_cw = I and t_cw = 0; the k1 config is still applied so that a world set on
another camera is brought into k1. Every 3D field is in the k1 camera frame, metres. Note that
this "world" is not our Z-up world: nothing here knows where the floor is.

Object canonical frame. BEHAVE's fit maps the template centred on its vertex MEAN m:
``v' = R (v - m) + t``. Our canonical mesh (docs/CONVENTIONS.md) is centred on its AABB centre
c, so ``v_canonical = v - c`` and ``object_t = t + R (c - m)`` (then mapped world -> k1). The
canonical axes are the template's own: BEHAVE templates are not re-oriented to Z up / front -Y.

Lens distortion (calibration.json ``opencv`` coefficients) is ignored: K is a pinhole model.

Split (:func:`split_sequences`): ``split.json`` in the root ({"train": [...], "test": [...]}
sequence names, BEHAVE's official 231 / 90) if present, else test = Date03 sequences, train =
the rest. val = every 10th train sequence in sorted order (the 10th, 20th, ...), taken out of
train. Listed sequences that are not on disk are skipped (partial downloads).
"""

from __future__ import annotations

import json
import pickle
import re
from pathlib import Path
from typing import NamedTuple, Sequence

import cv2
import numpy as np

from hoi_pipeline.data.categories import CATEGORY_NAMES, category_id
from hoi_pipeline.data.schema import ANNY_FIELDS, FIELDS_BY_NAME, FRAME_FIELDS, SPLITS
from hoi_pipeline.geometry.boxes import box_from_points
from hoi_pipeline.geometry.camera import BEHAVE_IMAGE_SIZE, intrinsics_matrix, resize_intrinsics
from hoi_pipeline.geometry.rotation import axis_angle_to_matrix

DEFAULT_SIZE = (320, 240)
"""(W, H) output image size in pixels."""

CAMERA = 1
"""The Kinect whose frames are read (BEHAVE tests on k1)."""

# Files of a frame folder that read_frame cannot do without; the masks are .jpg or .png (_find).
# Stems of the frame files; images and masks are .jpg or .png (_find), the depth map a .png.
_COLOR, _DEPTH = f"k{CAMERA}.color", f"k{CAMERA}.depth.png"
_PERSON_MASK = f"k{CAMERA}.person_mask"
_OBJECT_MASKS = (f"k{CAMERA}.obj_rend_mask", f"k{CAMERA}.obj_mask")  # the first that exists

VAL_EVERY = 10
"""Every VAL_EVERY-th train sequence (sorted) goes to val."""

TEST_DATE = "Date03"
"""Without a split.json, sequences of this date are the test split (BEHAVE's test set is all
Date03)."""

MASK_THRESHOLD = 127
"""Mask pixels above this grey level are set (BEHAVE's own threshold for its JPEG masks)."""

ALWAYS_ABSENT = ANNY_FIELDS | frozenset({"human_joints", "human_keypoints3d", "shape_index", "interaction"})
"""Schema fields that no BEHAVE frame of :func:`read_frame` provides (see the module docstring for why)."""

REGISTERED_ABSENT = ALWAYS_ABSENT - {"human_joints", "human_keypoints3d"}
"""Schema fields that a frame read with its body registration (:func:`read_frame_for_store`) lacks."""

REGISTRATION_BLOCK = 16
"""Consecutive frames of one sequence that :func:`register_block` registers in one task, the first
from a cold start and each next one warm-started from the one before: fixed, so that the stored
bodies do not depend on how the frames are split into tasks."""

REGISTRATION_RESIDUAL = "human_registration_residual_cm"
"""The extra per-frame key of :func:`read_frame_for_store`: the registration's residual, the mean
distance between the registered Anny surface and the fit's, cm (registration.surface_distance_m)."""

TEMPLATE_FILES = {
    **{name: f"{name}_f1000.ply" for name in CATEGORY_NAMES},
    "chairblack": "chairblack_f2500.ply",
    "chairwood": "chairwood_f2500.ply",
    "tablesquare": "tablesquare_f2000.ply",
    "monitor": "monitor_closed_f1000.ply",
}
"""Simplified template under ``objects/<obj>/`` that BEHAVE's object fits were made with."""

FIT_NAMES = {"chairblack": "chair", "chairwood": "chair", "basketball": "sports ball", "yogaball": "sports ball"}
"""Folder and file name of an object's fit where it is not the object's own: behave-dataset
stores these fits under its converted (detectron) names, ``chair/fit01/chair_fit.pkl`` and
``sports ball/fit01/sports ball_fit.pkl`` (seq_utils.get_obj_name(convert=True)), and looks
there first (frame_data.objfit_param_file)."""

SMPL_VERTEX_COUNT = 6890
_HIPS = ("upperleg01.L", "upperleg01.R")  # the registered body's hip joints (MAIN_BONES), its left and right
# Pelvis landmarks on the SMPL / SMPL-H body mesh: the left and right anterior and posterior
# superior iliac spines (LASIS, LPSIS / RASIS, RPSIS of the SMPL marker sets). The hips turn
# with the body, unlike the head or the hands.
_PELVIS_LEFT = (3156, 1781)
_PELVIS_RIGHT = (6573, 5246)

# OpenPose BODY_25 index of each COCO-17 keypoint, then of the 6 foot keypoints in COCO-WholeBody
# order (left big toe, left small toe, left heel, right big toe, right small toe, right heel).
BODY25_TO_COCO23 = (0, 16, 15, 18, 17, 5, 2, 6, 3, 7, 4, 12, 9, 13, 10, 14, 11, 19, 20, 21, 22, 23, 24)

_SEQUENCE_NAME = re.compile(r"^(Date\d\d)_(Sub\d\d)_([a-z]+)(?:_.+)?$")
_CAMERA_UP = np.array([0.0, -1.0, 0.0])  # image up in an upright OpenCV camera


class BehaveFormatError(ValueError):
    """A BEHAVE file or folder is missing, unreadable or not in the expected format; the
    message starts with its path."""


class FrameRef(NamedTuple):
    """One frame: ``<root>/sequences/<sequence>/<frame>/``, its object named ``object_name``."""

    sequence: str
    frame: str
    object_name: str

    @property
    def date(self) -> str:
        """Capture date of the sequence, e.g. 'Date03' (selects calibs/<date>/config)."""
        return self.sequence.split("_", 1)[0]

    def folder(self, root) -> Path:
        return Path(root) / "sequences" / self.sequence / self.frame

    def object_fit(self, root) -> Path:
        """BEHAVE's fit of the object to this frame: under the converted name (FIT_NAMES) if
        that file exists, else under the object's own name (the converted path when neither
        exists, so that a missing fit is named where behave-dataset looks first)."""
        names = dict.fromkeys((FIT_NAMES.get(self.object_name, self.object_name), self.object_name))
        paths = [self.folder(root) / name / "fit01" / f"{name}_fit.pkl" for name in names]
        return next((path for path in paths if path.is_file()), paths[0])

    def body_fit(self, root) -> Path:
        """BEHAVE's SMPL-H body mesh fitted to this frame."""
        return self.folder(root) / "person" / "fit02" / "person_fit.ply"


class Template(NamedTuple):
    """An object template in our canonical frame.

    vertices: (V, 3) float64 metres, centred on their AABB centre (template axes).
    faces: (F, 3) int64.
    fit_offset: (3,) float64 metres, AABB centre - vertex mean: BEHAVE's fits act on
        ``vertices + fit_offset`` (the template centred on its mean).
    """

    vertices: np.ndarray
    faces: np.ndarray
    fit_offset: np.ndarray


class Camera(NamedTuple):
    """Camera k1 for one frame at the output size.

    K: (3, 3) float64 intrinsics in pixels at the output size.
    R_cw: (3, 3) float64, t_cw: (3,) float64 metres: BEHAVE world -> k1 camera.
    native_size: (W, H) pixels the calibration is given at.
    """

    K: np.ndarray
    R_cw: np.ndarray
    t_cw: np.ndarray
    native_size: tuple[int, int]


# ---------------------------------------------------------------------------------------------
# Sequences, splits, frames


def parse_sequence_name(name: str) -> tuple[str, str]:
    """(date, object name) of a sequence name such as 'Date03_Sub04_chairwood_hand'.

    Raises:
        BehaveFormatError: the name does not follow Date0X_SubYY_<obj>[_action] or names an
            unknown object.
    """
    match = _SEQUENCE_NAME.match(name)
    if match is None:
        raise BehaveFormatError(f"{name}: not a BEHAVE sequence name (Date0X_SubYY_<object>[_action])")
    date, _, obj = match.groups()
    if obj not in CATEGORY_NAMES:
        raise BehaveFormatError(f"{name}: unknown object '{obj}'; known: {', '.join(CATEGORY_NAMES)}")
    return date, obj


def read_test_sequences(path) -> list[str]:
    """The test sequences a split file lists: CHORE's (``{"seqs": [...]}``) or ours (``{"test": [...]}``).

    Raises:
        BehaveFormatError: the file is missing, not JSON, or lists no sequence names.
    """
    listed = _read_json(Path(path))
    names = next((listed[k] for k in ("seqs", "test") if isinstance(listed, dict) and k in listed), None)
    if not (isinstance(names, list) and names and all(isinstance(n, str) for n in names)):
        raise BehaveFormatError(f"{path}: expected a list of sequence names under 'seqs' (CHORE's split file) or 'test'")
    return [Path(n).name for n in names]  # CHORE lists them as paths under its sequences folder


def split_sequences(root, test_sequences: Sequence[str] | None = None) -> dict[str, list[str]]:
    """Sequence names of each split (keys SPLITS), sorted, among the sequences on disk.

    Official split from ``root/split.json`` if present, else the Date03 rule; val is every
    VAL_EVERY-th train sequence (module docstring). ``test_sequences`` (:func:`read_test_sequences`)
    replace the test split and are taken out of train; without split.json every other sequence
    trains.
    """
    root = Path(root)
    sequences_dir = root / "sequences"
    if not sequences_dir.is_dir():
        raise BehaveFormatError(f"{sequences_dir}: missing (not a BEHAVE root)")
    # hidden folders (.ipynb_checkpoints, .git) are not sequences
    present = sorted(p.name for p in sequences_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    split_file = root / "split.json"
    if split_file.is_file():
        listed = _read_json(split_file)
        lists = [listed.get(key) if isinstance(listed, dict) else None for key in ("train", "test")]
        if not all(isinstance(names, list) and all(isinstance(n, str) for n in names) for names in lists):
            raise BehaveFormatError(f"{split_file}: expected lists of sequence names under 'train' and 'test'")
        train_all, test = (sorted(set(names) & set(present)) for names in lists)
    else:
        test = [s for s in present if s.startswith(TEST_DATE + "_")]
        train_all = [s for s in present if not s.startswith(TEST_DATE + "_")]
    if test_sequences is not None:  # the listed sequences are the test split; without split.json the rest train
        test = sorted(set(test_sequences) & set(present))
        train_all = [s for s in (train_all if split_file.is_file() else present) if s not in set(test)]
    val = train_all[VAL_EVERY - 1 :: VAL_EVERY]
    train = sorted(set(train_all) - set(val))
    return {"train": train, "val": val, "test": test}


def list_frames(root, split: str, test_sequences: Sequence[str] | None = None) -> list[FrameRef]:
    """Frames (``t*.000`` folders) of the split's sequences, sorted by sequence then frame.

    Frames are listed without opening their files: :func:`missing_frame_files` finds the
    files they lack, and a frame with a damaged one raises in :func:`read_frame`.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    sequences_dir = Path(root) / "sequences"
    refs = []
    for sequence in split_sequences(root, test_sequences)[split]:
        try:
            _, obj = parse_sequence_name(sequence)
        except BehaveFormatError as error:
            raise BehaveFormatError(f"{sequences_dir / sequence}: {error}") from None
        frames = sorted(p.name for p in (sequences_dir / sequence).glob("t*.000") if p.is_dir())
        refs += [FrameRef(sequence, frame, obj) for frame in frames]
    return refs


def missing_frame_files(root, refs: Sequence[FrameRef]) -> list[Path]:
    """The files that :func:`read_frame` needs of these frames and that are missing or empty, in
    frame order. By stat alone (nothing is decoded), so that a reader can refuse them before it
    reads the first frame rather than fail at the frame that lacks one; a mask with neither a
    .jpg nor a .png is named by its .jpg.
    """
    root = Path(root)
    missing = []
    for ref in refs:
        folder = ref.folder(root)
        needed = [folder / _DEPTH]
        needed += [_find(folder, stems, required=False) or folder / f"{stems[0]}.jpg"
                   for stems in ((_COLOR,), (_PERSON_MASK,), _OBJECT_MASKS)]
        needed += [ref.object_fit(root), ref.body_fit(root)]
        missing += [path for path in needed if not (path.is_file() and path.stat().st_size > 0)]
    return missing


def absent_fields(frame: dict | None = None) -> frozenset[str]:
    """Schema fields BEHAVE does not provide.

    Args:
        frame: a dict from :func:`read_frame`, or None.

    Returns:
        Without a frame: :data:`ALWAYS_ABSENT`. With one: the schema fields missing from it,
        i.e. ALWAYS_ABSENT plus human_keypoints2d when the frame has no ``k1.color.json``
        (a split whose frames differ there must drop human_keypoints2d from all of them).
    """
    if frame is None:
        return ALWAYS_ABSENT
    return frozenset(f.name for f in FRAME_FIELDS if f.name not in frame)


# ---------------------------------------------------------------------------------------------
# Frames


def read_frame(root, ref: FrameRef, size: tuple[int, int] = DEFAULT_SIZE,
               visibility_threshold: float | None = None, registration: dict | None = None) -> dict | None:
    """One BEHAVE frame of camera k1 as a schema frame dict (module docstring for the sources).

    Args:
        root: BEHAVE root folder.
        ref: the frame, from :func:`list_frames`.
        size: (W, H) output image size in pixels.
        visibility_threshold: if given, a frame whose visibility is below it is skipped
            (None is returned) before its images, depth and body are read.
        registration: this frame's body registration (an item of :func:`register_block`'s list):
            the human fields are the registered Anny body's (:func:`registered_human_fields`),
            with :data:`REGISTRATION_RESIDUAL`.

    Returns:
        Schema fields except :func:`absent_fields` (frame), in the schema's dtypes, 3D fields in
        the k1 camera frame in metres, images (H, W); plus ``human_keypoints2d_score`` (23,)
        float32 OpenPose scores in [0, 1] when human_keypoints2d is present (0 = not detected).
        None if skipped for low visibility.

    Raises:
        BehaveFormatError: a needed file is missing or unreadable (the message names it).
    """
    root = Path(root)
    folder = ref.folder(root)
    camera = read_camera(root, ref, size)
    obj, obj_vertices, faces = _object_fields(root, ref, camera)
    masks = _object_masks(folder, obj_vertices, faces, camera.K, size, camera.native_size)
    if visibility_threshold is not None and masks["visibility"] < visibility_threshold:
        return None
    image, native_size = _read_color(_find(folder, (_COLOR,)), size, camera.native_size)
    frame = {
        "image": image,
        "depth": _read_depth(folder / _DEPTH, size, camera.native_size),
        "human_mask": _read_mask(_find(folder, (_PERSON_MASK,)), size, camera.native_size),
        **masks,
        "K": camera.K,
        "R_cw": camera.R_cw,
        "t_cw": camera.t_cw,
        **obj,
        **(_human_fields(ref.body_fit(root), camera) if registration is None
           else registered_human_fields(read_body_mesh(root, ref, camera)[0], registration)),
    }
    keypoints_file = folder / f"k{CAMERA}.color.json"
    if keypoints_file.is_file():
        frame["human_keypoints2d"], frame["human_keypoints2d_score"] = _read_keypoints(
            keypoints_file, native_size, size)
    return _schema_dtypes(frame)


def read_body_faces(root, ref: FrameRef) -> np.ndarray:
    """(F, 3) int32 faces of the fitted body mesh of a frame (the topology of read_frame's human_vertices)."""
    _, faces = _read_mesh(ref.body_fit(root))
    return faces.astype(np.int32)


def read_body_mesh(root, ref: FrameRef, camera: Camera | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The frame's body fit ``person/fit02/person_fit.ply`` in the k1 camera frame: vertices (V, 3)
    float64 metres in file order, faces (F, 3) int64; any topology. camera: the frame's
    (:func:`read_camera`; read when None)."""
    camera = read_camera(root, ref) if camera is None else camera
    vertices, faces = _read_mesh(ref.body_fit(Path(root)))
    return vertices @ camera.R_cw.T + camera.t_cw, faces


def register_block(item: tuple) -> list[dict]:
    """Anny registered to the body fits of consecutive frames of one sequence, in the k1 camera
    frame (up = image up): ``item = (root, refs, steps)``, at most :data:`REGISTRATION_BLOCK`
    refs; the first frame from a cold start with ``steps`` pose steps (and min(40, steps) rigid
    steps per heading), each next one warm-started from the one before with half as many
    (registration.register_sequence).

    Returns:
        per frame, registration.Registration.parameters() plus "seconds" (the frame's share of
        the block's wall time).
    """
    import time

    from hoi_pipeline.human.registration import register_sequence

    root, refs, steps = item
    if len(refs) > REGISTRATION_BLOCK or len({r.sequence for r in refs}) > 1:
        raise ValueError(f"register_block: {len(refs)} frames of {len({r.sequence for r in refs})} sequences; "
                         f"at most {REGISTRATION_BLOCK} of one")
    t0 = time.perf_counter()
    out = register_sequence([read_body_mesh(root, ref) for ref in refs], _CAMERA_UP, pose_steps=steps,
                            warm_steps=max(1, steps // 2), rigid_steps=min(40, steps))
    seconds = (time.perf_counter() - t0) / max(1, len(refs))
    return [{**params, "seconds": seconds} for params in out]


def registration_blocks(refs: Sequence[FrameRef]) -> list[list[FrameRef]]:
    """refs cut into runs of consecutive frames of one sequence, at most REGISTRATION_BLOCK each, in order."""
    blocks: list[list[FrameRef]] = []
    for ref in refs:
        if not blocks or blocks[-1][-1].sequence != ref.sequence or len(blocks[-1]) == REGISTRATION_BLOCK:
            blocks.append([])
        blocks[-1].append(ref)
    return blocks


def registered_human_fields(fit_vertices: np.ndarray, registration: dict) -> dict:
    """The human fields of a frame from its body registration, camera frame, metres, float64.

    human_vertices (13718, 3), human_joints (len(MAIN_BONES), 3), human_keypoints3d (23, 3): the
    registered Anny body (registration.pose_parameters); the human box: upright, its heading the
    registered body's (:func:`registered_box_rotation`), around the fit's own vertices
    ``fit_vertices`` (V, 3) (the measured body, not its registration); and
    :data:`REGISTRATION_RESIDUAL` (cm).
    """
    from hoi_pipeline.human.registration import pose_parameters

    vertices, joints, keypoints = pose_parameters(registration)
    rotation = registered_box_rotation(joints)
    centre, dims = box_from_points(fit_vertices, rotation)
    return {"human_vertices": vertices, "human_joints": joints, "human_keypoints3d": keypoints,
            "human_box_center": centre, "human_box_dims": dims, "human_box_R": rotation,
            REGISTRATION_RESIDUAL: np.float32(registration["residual_cm"])}


def registered_box_rotation(joints: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) box -> camera of the upright human box of a registered Anny body: z = image
    up as in :func:`upright_box_rotation`, x = the body's left from its hip joints (left hip - right
    hip, made perpendicular to z), y = z cross x, so the body faces -y, as a synthetic frame's box
    faces with its body's root. joints: (len(MAIN_BONES), 3) camera frame, metres."""
    from hoi_pipeline.human.anny_body import MAIN_BONES

    left, right = (joints[MAIN_BONES.index(name)] for name in _HIPS)
    return _upright_rotation(np.asarray(left - right, np.float64))


def read_frame_for_store(item: tuple) -> dict:
    """A frame as the dataset stage stores it: ``item = (root, ref, size, shape_index,
    native_visibility, registration)``.

    Adds ``shape_index`` (the template's row in the shapes table). Keypoints are always
    present so that every frame of a split has the same fields: NaN with score 0 where the
    frame has no OpenPose file. With ``native_visibility`` the visibility is CHORE's
    (:func:`native_visibility`), not the one at the output size. ``registration`` (the frame's
    item of :func:`register_block`, or None): the human fields of the registered body
    (:func:`read_frame`).
    """
    root, ref, size, shape_index, native, registration = item
    frame = read_frame(root, ref, size, registration=registration)
    if native:
        frame["visibility"] = np.float32(native_visibility(ref.folder(Path(root))))
    frame["shape_index"] = np.int32(shape_index)
    if "human_keypoints2d" not in frame:
        frame["human_keypoints2d"] = np.full((23, 2), np.nan, np.float32)
        frame["human_keypoints2d_score"] = np.zeros(23, np.float32)
    return frame


def frame_visibility(root, ref: FrameRef, size: tuple[int, int] = DEFAULT_SIZE) -> float:
    """The frame's visibility as :func:`read_frame` computes it, reading only what it needs."""
    root = Path(root)
    camera = read_camera(root, ref, size)
    _, obj_vertices, faces = _object_fields(root, ref, camera)
    return _object_masks(ref.folder(root), obj_vertices, faces, camera.K, size, camera.native_size)["visibility"]


def has_full_mask(root, ref: FrameRef) -> bool:
    """Whether the frame has BEHAVE's (CHORE's released) rendering of the object without the human."""
    return _find(ref.folder(Path(root)), (f"k{CAMERA}.obj_rend_full",), required=False) is not None


def native_visibility(folder: Path) -> float:
    """CHORE's visibility of a frame: |visible object mask| / |full object mask OR visible| at
    the masks' own (native) resolution, from k1.obj_rend_mask (or obj_mask) and k1.obj_rend_full.

    Raises:
        BehaveFormatError: a mask is missing or unreadable.
    """
    visible = _read_image(_find(folder, _OBJECT_MASKS), cv2.IMREAD_GRAYSCALE) > MASK_THRESHOLD
    full = _read_image(_find(folder, (f"k{CAMERA}.obj_rend_full",)), cv2.IMREAD_GRAYSCALE) > MASK_THRESHOLD
    if full.shape != visible.shape:
        raise BehaveFormatError(f"{folder}: the full and the visible object masks differ in size "
                                f"({full.shape[1]}x{full.shape[0]} against {visible.shape[1]}x{visible.shape[0]})")
    n_full = int((full | visible).sum())
    return float(visible.sum()) / n_full if n_full else 0.0


def filter_visible(root, refs: Sequence[FrameRef], threshold: float,
                   size: tuple[int, int] = DEFAULT_SIZE) -> list[FrameRef]:
    """The frames whose visibility is at least ``threshold`` (BEHAVE's standard test: 0.3)."""
    return [ref for ref in refs if frame_visibility(root, ref, size) >= threshold]


def _schema_dtypes(frame: dict) -> dict:
    """Arrays in the schema's dtypes; keys outside the schema keep theirs."""
    return {name: np.asarray(value, dtype=FIELDS_BY_NAME[name].dtype) if name in FIELDS_BY_NAME
            else np.asarray(value) for name, value in frame.items()}


# ---------------------------------------------------------------------------------------------
# Camera


def read_camera(root, ref: FrameRef, size: tuple[int, int] = DEFAULT_SIZE) -> Camera:
    """Camera k1 of a frame's sequence, intrinsics scaled to ``size`` (W, H)."""
    config, intrinsic = calibration_folders(root, ref.sequence)
    K_native, native_size = read_intrinsics(intrinsic)
    R_cw, t_cw = read_world_to_camera(config)
    return Camera(resize_intrinsics(K_native, native_size, size), R_cw, t_cw, native_size)


def calibration_folders(root, sequence: str) -> tuple[Path, Path]:
    """(config folder, intrinsics folder) of a sequence (module docstring: Calibration folders).

    Raises:
        BehaveFormatError: the sequence's info.json is not a JSON object.
    """
    root = Path(root)
    date = sequence.split("_", 1)[0]
    defaults = {"config": root / "calibs" / date / "config", "intrinsic": root / "calibs" / "intrinsics"}
    info_file = root / "sequences" / sequence / "info.json"
    info = _read_json(info_file) if info_file.is_file() else {}
    if not isinstance(info, dict):
        raise BehaveFormatError(f"{info_file}: expected a JSON object (behave-dataset's sequence info)")
    folders = []
    for key, default in defaults.items():
        candidates = []
        if isinstance(info.get(key), str) and info[key]:
            named = root / "sequences" / sequence / info[key]  # an absolute path stays itself
            candidates.append(named)
            parts = Path(info[key]).parts
            if "calibs" in parts:
                last = len(parts) - 1 - parts[::-1].index("calibs")
                candidates.append(root.joinpath(*parts[last:]))
        folders.append(next((c for c in candidates if c.is_dir()), default))
    return folders[0], folders[1]


def read_intrinsics(folder) -> tuple[np.ndarray, tuple[int, int]]:
    """k1 colour intrinsics from ``<folder>/1/calibration.json`` (``calibs/intrinsics``).

    Reads ``{"color": {"fx", "fy", "cx", "cy"[, "width", "height"]}}`` (BEHAVE's file has
    more keys: distortion under "opencv", the depth camera, colour-depth extrinsics; they are
    not used). Without width and height the native size is BEHAVE's 2048 x 1536.

    Returns:
        K (3, 3) float64 pixels at the native size, and that size (W, H).
    """
    path = Path(folder) / str(CAMERA) / "calibration.json"
    calibration = _read_json(path)
    try:
        color = calibration["color"]
        K = intrinsics_matrix(*(float(color[key]) for key in ("fx", "fy", "cx", "cy")))
        native_size = (int(color.get("width", BEHAVE_IMAGE_SIZE[0])), int(color.get("height", BEHAVE_IMAGE_SIZE[1])))
    except (KeyError, TypeError, ValueError, AttributeError) as error:
        raise BehaveFormatError(f"{path}: expected 'color' with numbers fx, fy, cx, cy ({error!r})") from None
    return _finite(path, "'color' fx, fy, cx, cy", K), native_size


def read_world_to_camera(folder) -> tuple[np.ndarray, np.ndarray]:
    """BEHAVE world -> k1 camera, (R_cw (3, 3), t_cw (3,) metres), float64.

    ``<folder>/1/config.json`` (``calibs/<Date0X>/config``) holds k1 -> world ({"rotation": 9 row-major,
    "translation": 3}); its inverse is returned. Absent file: identity (world = k1).
    """
    path = Path(folder) / str(CAMERA) / "config.json"
    if not path.is_file():
        return np.eye(3), np.zeros(3)
    config = _read_json(path)
    try:
        rotation = np.asarray(config["rotation"], dtype=np.float64).reshape(3, 3)
        translation = np.asarray(config["translation"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError) as error:
        raise BehaveFormatError(f"{path}: expected 'rotation' (9) and 'translation' (3) ({error!r})") from None
    _finite(path, "'rotation' and 'translation'", np.concatenate([rotation.ravel(), translation]))
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-4):
        raise BehaveFormatError(f"{path}: 'rotation' is not a rotation matrix")
    return rotation.T, -rotation.T @ translation


# ---------------------------------------------------------------------------------------------
# Object


def read_template(root, name: str) -> Template:
    """The simplified template of object ``name`` (TEMPLATE_FILES) in our canonical frame."""
    vertices, faces = _read_mesh(Path(root) / "objects" / name / TEMPLATE_FILES[name])
    centre = (vertices.min(0) + vertices.max(0)) / 2.0
    return Template(vertices - centre, faces, centre - vertices.mean(0))


def read_object_fit(path) -> tuple[np.ndarray, np.ndarray]:
    """BEHAVE object fit ``<obj>_fit.pkl``: rotation R (3, 3) from ``angle`` (axis-angle,
    radians) and ``trans`` t (3,) metres, float64, with v_world = R (v - mean) + t."""
    fit = _read_pickle(Path(path))
    try:
        angle = np.asarray(fit["angle"], dtype=np.float64).reshape(3)
        trans = np.asarray(fit["trans"], dtype=np.float64).reshape(3)
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise BehaveFormatError(f"{path}: expected 'angle' (3) and 'trans' (3) ({error!r})") from None
    _finite(path, "'angle' and 'trans'", np.concatenate([angle, trans]))
    return axis_angle_to_matrix(angle), trans


def _object_fields(root: Path, ref: FrameRef, camera: Camera):
    """Object schema fields, and the fitted template in the camera frame.

    Returns:
        dict of category, object_R, object_t, object_box_center/dims/R (float64); vertices
        (V, 3) float64 camera frame, metres; faces (F, 3) int64.
    """
    template = read_template(root, ref.object_name)
    R_fit, t_fit = read_object_fit(ref.object_fit(root))
    # v_world = R_fit (v_canonical + fit_offset) + t_fit, then world -> camera.
    rotation = camera.R_cw @ R_fit
    translation = camera.R_cw @ (R_fit @ template.fit_offset + t_fit) + camera.t_cw
    vertices = template.vertices @ rotation.T + translation
    centre, dims = box_from_points(vertices, rotation)
    fields = {
        "category": category_id(ref.object_name),
        "object_R": rotation,
        "object_t": translation,
        "object_box_center": centre,
        "object_box_dims": dims,
        "object_box_R": rotation,
    }
    return fields, vertices, template.faces


def _object_masks(folder: Path, vertices: np.ndarray, faces: np.ndarray, K: np.ndarray,
                  size: tuple[int, int], native_size: tuple[int, int]) -> dict:
    """object_mask, object_mask_full (H, W) bool and visibility (float).

    The full mask is BEHAVE's rendering without the human if shipped, else our ray cast of the
    fitted template; it is united with the visible mask, since a visible object pixel is part
    of the unoccluded silhouette by definition (and a ray cast differs from BEHAVE's renderer
    along the outline), so that visibility stays <= 1.
    """
    visible = _read_mask(_find(folder, _OBJECT_MASKS), size, native_size)
    full_file = _find(folder, (f"k{CAMERA}.obj_rend_full",), required=False)
    full = _read_mask(full_file, size, native_size) if full_file else render_silhouette(vertices, faces, K, size)
    full |= visible
    n_full = int(full.sum())
    visibility = float(visible.sum()) / n_full if n_full else 0.0
    return {"object_mask": visible, "object_mask_full": full, "visibility": visibility}


def render_silhouette(vertices: np.ndarray, faces: np.ndarray, K: np.ndarray,
                      size: tuple[int, int]) -> np.ndarray:
    """Pixels whose ray (through the pixel centre) hits a mesh, by embree ray casting.

    Args:
        vertices: (V, 3) camera frame, metres. faces: (F, 3) int.
        K: (3, 3) intrinsics at ``size``, pixels.
        size: (W, H) pixels.

    Returns:
        (H, W) bool.
    """
    import trimesh
    # By name, so that a missing embreex fails instead of falling back to the slow numpy caster.
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    width, height = size
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pixels = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], -1)
    directions = pixels @ np.linalg.inv(K).T
    intersector = RayMeshIntersector(trimesh.Trimesh(vertices, faces, process=False))
    return intersector.intersects_any(np.zeros_like(directions), directions).reshape(height, width)


# ---------------------------------------------------------------------------------------------
# Human


def _human_fields(path: Path, camera: Camera) -> dict:
    """human_vertices (V, 3) of the body fit (any topology) and the upright human box, camera
    frame, metres, float64."""
    vertices, _ = _read_mesh(path)
    vertices = vertices @ camera.R_cw.T + camera.t_cw
    rotation = upright_box_rotation(vertices)
    centre, dims = box_from_points(vertices, rotation)
    return {"human_vertices": vertices, "human_box_center": centre, "human_box_dims": dims,
            "human_box_R": rotation}


def upright_box_rotation(vertices: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) box -> camera of the upright human box.

    Box z = image up, (0, -1, 0) in the camera frame: BEHAVE's Kinects stand upright, so this
    approximates the gravity direction, which BEHAVE does not give. Box x = the body's left,
    from the SMPL pelvis landmarks when the mesh has SMPL topology (V = 6890), projected
    perpendicular to z; box y = z cross x then points backwards, so the body faces -y as Anny
    does (docs/CONVENTIONS.md). Other meshes, or a degenerate pelvis, get the camera's x axis
    as box x (no yaw).

    Args:
        vertices: (V, 3) body mesh vertices, camera frame, metres.
    """
    left = np.zeros(3)
    if len(vertices) == SMPL_VERTEX_COUNT:
        left = vertices[list(_PELVIS_LEFT)].mean(0) - vertices[list(_PELVIS_RIGHT)].mean(0)
    return _upright_rotation(left)


def _upright_rotation(left: np.ndarray) -> np.ndarray:
    """Box -> camera rotation with z = image up and x = ``left`` (3,) made perpendicular to it
    (the camera's x where that leaves less than 1e-6 m)."""
    left = left - (left @ _CAMERA_UP) * _CAMERA_UP
    left = left / np.linalg.norm(left) if np.linalg.norm(left) > 1e-6 else np.array([1.0, 0.0, 0.0])
    return np.stack([left, np.cross(_CAMERA_UP, left), _CAMERA_UP], -1)


def _read_keypoints(path: Path, native_size: tuple[int, int], size: tuple[int, int]):
    """OpenPose BODY_25 ``body_joints`` (75 = 25 x (u, v, score), native pixels) of a
    ``k1.color.json``, as COCO-17 + 6 foot keypoints at ``size``.

    Returns:
        keypoints (23, 2) float64 pixels at ``size``; scores (23,) float64.
    """
    data = _read_json(path)
    try:
        joints = np.asarray(data["body_joints"], dtype=np.float64).reshape(25, 3)[list(BODY25_TO_COCO23)]
    except (KeyError, TypeError, ValueError) as error:
        raise BehaveFormatError(f"{path}: expected 'body_joints' with 25 x 3 numbers (BODY_25) ({error!r})") from None
    _finite(path, "'body_joints'", joints)
    scale = np.array(size, dtype=np.float64) / np.array(native_size, dtype=np.float64)
    # Pixel centres map as u -> s (u + 0.5) - 0.5 under a resize (geometry/camera.py).
    return scale * (joints[:, :2] + 0.5) - 0.5, joints[:, 2]


# ---------------------------------------------------------------------------------------------
# Files


def _find(folder: Path, stems: Sequence[str], required: bool = True) -> Path | None:
    """The first of ``folder/<stem>.jpg``, ``folder/<stem>.png`` (BEHAVE ships either) over the
    stems in order; None if none exists and not required."""
    candidates = [folder / f"{stem}.{ext}" for stem in stems for ext in ("jpg", "png")]
    for path in candidates:
        if path.is_file():
            return path
    if required:
        raise BehaveFormatError(f"{candidates[0]}: missing (nor {', '.join(c.name for c in candidates[1:])})")
    return None


def _require(path: Path) -> Path:
    if not path.is_file():
        raise BehaveFormatError(f"{path}: missing")
    return path


def _read_json(path: Path):
    text = _require(path).read_bytes()
    try:
        return json.loads(text)
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise BehaveFormatError(f"{path}: not valid JSON ({error})") from None


def _read_pickle(path: Path):
    _require(path)
    try:
        with path.open("rb") as file:
            # latin1: BEHAVE's pickles may hold numpy arrays pickled by Python 2.
            return pickle.load(file, encoding="latin1")
    except (pickle.UnpicklingError, EOFError, ValueError, AttributeError, ImportError) as error:
        raise BehaveFormatError(f"{path}: not a readable pickle ({error!r})") from None


def _read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (V, 3) float64 and faces (F, 3) int64 of a .ply, in file order."""
    import trimesh

    _require(path)
    try:
        # process=False keeps the file's vertex order (SMPL landmarks are vertex indices).
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as error:  # trimesh raises many kinds on a broken file
        raise BehaveFormatError(f"{path}: not a readable mesh ({error!r})") from None
    if len(mesh.vertices) == 0:
        raise BehaveFormatError(f"{path}: mesh has no vertices")
    vertices = _finite(path, "vertex coordinates", np.asarray(mesh.vertices, dtype=np.float64))
    return vertices, np.asarray(mesh.faces, dtype=np.int64)


def _finite(path: Path, what: str, values: np.ndarray) -> np.ndarray:
    """values, or BehaveFormatError naming the file if any is NaN or infinite."""
    bad = int(np.count_nonzero(~np.isfinite(values)))
    if bad:
        raise BehaveFormatError(f"{path}: {what}: {bad} non-finite value(s)")
    return values


# The bytes a complete file of each format ends with: a JPEG's end-of-image marker, a PNG's IEND
# chunk (its empty data and CRC).
_JPEG, _JPEG_END = b"\xff\xd8\xff", b"\xff\xd9"
_PNG, _PNG_END = b"\x89PNG\r\n\x1a\n", b"\x00\x00\x00\x00IEND\xaeB`\x82"
_TAIL = 4096  # bytes of a file's end looked at: a file may be padded with zeros after its end


def _cut_short(path: Path) -> str | None:
    """What is missing at the end of a JPEG or PNG whose encoding stops before it is complete
    (a copy cut off, a disk that filled up), else None. libjpeg only warns about a truncated
    JPEG ("Premature end of JPEG file") and cv2.imread returns the decoded part with the rest
    filled in, so the structure is checked here: a JPEG ends with its end-of-image marker
    FF D9, a PNG with its IEND chunk (zero padding after either allowed: decoders stop there)."""
    with path.open("rb") as file:
        head = file.read(len(_PNG))
        file.seek(max(0, path.stat().st_size - _TAIL))
        tail = file.read()
    tail = tail.rstrip(b"\x00")
    if head.startswith(_JPEG) and not tail.endswith(_JPEG_END):
        return "a JPEG without its end-of-image marker FF D9"
    if head.startswith(_PNG) and not tail.endswith(_PNG_END):
        return "a PNG without its closing IEND chunk"
    return None


def _read_image(path: Path, flags: int) -> np.ndarray:
    """A frame's image file as cv2.imread reads it with ``flags``.

    Raises:
        BehaveFormatError: the file is missing, not an image, or cut short (naming the file and
            its frame, ``<sequence>/<frame>``), before any of it is used.
    """
    _require(path)
    cut = _cut_short(path)
    if cut is not None:
        raise BehaveFormatError(f"{path}: truncated: {cut} (frame {path.parent.parent.name}/{path.parent.name}); "
                                "the file is incomplete, copy it again")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise BehaveFormatError(f"{path}: not a readable image")
    return image


def _resize(image: np.ndarray, size: tuple[int, int], interpolation: int) -> np.ndarray:
    if image.shape[1::-1] == tuple(size):
        return image
    return cv2.resize(image, tuple(size), interpolation=interpolation)


def _check_aspect(path: Path, image_size: tuple[int, int], native_size: tuple[int, int]) -> None:
    """An image, mask or depth map must have the colour calibration's aspect ratio: all are
    resized to the output size and read with the colour camera's K, so one of another aspect
    (e.g. a raw 640 x 576 Kinect depth map, not registered to colour) would be stretched out of
    line with it."""
    (w, h), (cw, ch) = image_size, native_size
    if abs(w * ch - h * cw) > 0.01 * w * ch:
        raise BehaveFormatError(f"{path}: {w}x{h} does not have the aspect of the colour calibration's {cw}x{ch} "
                                "(colour, masks and depth must be registered to the colour camera)")


def _read_color(path: Path, size: tuple[int, int], native_size: tuple[int, int]):
    """RGB (H, W, 3) uint8 at ``size`` and the file's own size (W, H)."""
    bgr = _read_image(path, cv2.IMREAD_COLOR)
    image_size = bgr.shape[1::-1]
    _check_aspect(path, image_size, native_size)
    return cv2.cvtColor(_resize(bgr, size, cv2.INTER_AREA), cv2.COLOR_BGR2RGB), image_size


def _read_mask(path: Path, size: tuple[int, int], native_size: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: grey level > MASK_THRESHOLD after an area resize (a majority vote when
    shrinking, which nearest-neighbour sampling of a JPEG mask is not)."""
    grey = _read_image(path, cv2.IMREAD_GRAYSCALE)
    _check_aspect(path, grey.shape[1::-1], native_size)
    return _resize(grey, size, cv2.INTER_AREA) > MASK_THRESHOLD


def _read_depth(path: Path, size: tuple[int, int], native_size: tuple[int, int]) -> np.ndarray:
    """(H, W) float64 metres from a uint16 millimetre png registered to the colour image; 0 = no
    measurement. Nearest neighbour, so that no depth is invented across an edge or next to a hole."""
    depth = _read_image(path, cv2.IMREAD_UNCHANGED)
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise BehaveFormatError(f"{path}: expected a one-channel uint16 png (mm), got {depth.dtype} {depth.shape}")
    _check_aspect(path, depth.shape[1::-1], native_size)
    return _resize(depth, size, cv2.INTER_NEAREST_EXACT).astype(np.float64) / 1000.0
