"""Tests of the BEHAVE reader on a tiny fixture written in BEHAVE's exact layout.

The body fits are SMPL-free: each frame's ``person_fit.ply`` is a posed Anny body (its own pose,
phenotypes and heading) subdivided once, a mesh of 54,848 vertices that shares no vertex index
with Anny's 13,718 or SMPL's 6,890; its joints are the truth the registration is tested on.

Two sequences: Date01 (train; k1 config not the identity, shipped full object mask, jpg
images and masks, no OpenPose file, two frames, an info.json with the capture machine's absolute
calibration paths) and Date03 (test; identity config, full mask left to the ray cast, png
images and masks, the object mask as k1.obj_mask (no k1.obj_rend_mask), OpenPose keypoints, the
chair's fit under behave-dataset's converted name chair/fit01/chair_fit.pkl, an info.json with
relative calibration paths, one frame). Expected values are computed here from the
written numbers with independent code (scipy rotations, explicit formulas, a 2D convex hull).
"""

import json
import pickle
import re
import shutil

import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.transform import Rotation

from hoi_pipeline.data import behave
from hoi_pipeline.data.categories import category_id
from hoi_pipeline.data.schema import check_frame
from hoi_pipeline.geometry.boxes import points_in_box

W, H = 64, 48  # fixture image size: BEHAVE's 2048 x 1536 divided by 32
NATIVE_K = {"fx": 979.784, "fy": 979.840, "cx": 1018.952, "cy": 779.486}  # at 2048 x 1536
SIZES = {"H": H, "W": W}  # V: the fixture body's own vertex count (body_mesh)

SEQ_TRAIN = "Date01_Sub01_boxlarge_hand"
SEQ_TEST = "Date03_Sub04_chairwood_sit"

# BEHAVE world -> k1 is the inverse of this k1 -> world pose (Date01 only).
CONFIG_R = Rotation.from_rotvec([0.0, np.deg2rad(10.0), 0.0]).as_matrix()
CONFIG_T = np.array([0.1, 0.0, 0.05])

OBJECTS = {
    # name: template box extents and offset (template frame), fit axis-angle and translation
    SEQ_TRAIN: dict(extents=(0.4, 0.3, 0.2), offset=(0.5, -0.2, 1.0),
                    angle=(0.3, -0.5, 0.2), trans=(0.1, 0.05, 2.0)),
    SEQ_TEST: dict(extents=(0.5, 0.45, 0.9), offset=(-0.3, 0.4, 0.2),
                   angle=(0.0, 0.4, 0.1), trans=(-0.1, 0.1, 2.5)),
}
TEMPLATE_FILES = {SEQ_TRAIN: "boxlarge/boxlarge_f1000.ply", SEQ_TEST: "chairwood/chairwood_f2500.ply"}

# Date01 masks: the full object rectangle, the human hiding its left 6 columns.
FULL_RECT = (slice(18, 30), slice(24, 40))  # 12 x 16 = 192 pixels
HIDDEN_COLUMNS = slice(24, 30)  # 12 x 6 = 72 pixels hidden -> visibility 120 / 192
PERSON_RECT = (slice(10, 40), slice(20, 30))

YAW = np.deg2rad(30.0)
BODY_LEFT = np.array([np.cos(YAW), 0.0, np.sin(YAW)])  # the body's left, camera frame (Date03)
BODY_CENTRE = np.array([0.1, 0.0, 2.2])  # the body's pelvis, camera frame
# Per frame: main-bone axis-angles (rad), phenotypes, and the heading (the body's left turned by
# this yaw from the camera's x about the image's up); the train sequence's frames differ a little,
# as consecutive frames do.
BODY_POSES = {
    (SEQ_TRAIN, "t0003.000"): ({"upperarm01.R": (0.0, 0.4, 0.3), "lowerarm01.R": (0.5, 0.0, 0.0), "spine03": (0.15, 0, 0)},
                               (0.2, 0.6, 0.5, 0.4, 0.6, 0.5), np.deg2rad(-20.0)),
    (SEQ_TRAIN, "t0004.000"): ({"upperarm01.R": (0.0, 0.5, 0.3), "lowerarm01.R": (0.7, 0.0, 0.0), "spine03": (0.2, 0, 0)},
                               (0.2, 0.6, 0.5, 0.4, 0.6, 0.5), np.deg2rad(-12.0)),
    (SEQ_TEST, "t0010.000"): ({"upperleg01.L": (0.5, 0, 0), "lowerleg01.L": (-0.6, 0, 0), "upperarm01.L": (0.3, 0, -0.3)},
                              (0.8, 0.5, 0.4, 0.6, 0.3, 0.5), YAW),
}


# ---------------------------------------------------------------------------------------------
# Fixture writers


def template_mesh(spec) -> trimesh.Trimesh:
    """A box of known extents whose +x faces are subdivided, so that its vertex mean (what
    BEHAVE centres on) differs from its AABB centre (what we centre on)."""
    box = trimesh.creation.box(extents=spec["extents"])
    plus_x = np.flatnonzero(box.triangles_center[:, 0] > 0)
    box = box.subdivide(face_index=plus_x).subdivide()
    box.apply_translation(spec["offset"])
    return box


def object_mask_full_expected(vertices_cam, K) -> tuple[np.ndarray, np.ndarray]:
    """Pixels whose centre is inside / near the convex hull of the projected convex mesh.

    Returns:
        inside: (H, W) bool, centre inside by more than 0.05 px; near: inside or within 0.05 px.
    """
    uv = vertices_cam[:, :2] / vertices_cam[:, 2:] * np.diag(K)[:2] + K[:2, 2]
    hull = ConvexHull(uv)
    u, v = np.meshgrid(np.arange(W), np.arange(H))
    centres = np.stack([u.ravel(), v.ravel()], -1).astype(np.float64)
    # Each hull equation is n . p + b <= 0 inside, with |n| = 1: a signed distance in pixels.
    signed = (centres @ hull.equations[:, :2].T + hull.equations[:, 2]).max(1).reshape(H, W)
    return signed < -0.05, signed < 0.05


def body_mesh(key):
    """The frame's body fit in the camera frame: a posed Anny body (BODY_POSES[key]) facing the
    camera turned by its yaw, its pelvis at BODY_CENTRE, subdivided once (another topology).

    Returns:
        vertices (54848, 3) float64, faces (109680, 3) int64, joints (len(MAIN_BONES), 3) float64
        (Anny's MAIN_BONES heads, the truth), left (3,) the body's left; metres.
    """
    from hoi_pipeline.human.anny_body import ANNY_TO_OPENCV
    from tests.bodies import posed_anny

    bones, phenotypes, yaw = BODY_POSES[key]
    V, J, faces = posed_anny(bones, phenotypes)
    turn = np.array([[np.cos(yaw), 0.0, -np.sin(yaw)], [0.0, 1.0, 0.0], [np.sin(yaw), 0.0, np.cos(yaw)]])
    A = turn @ ANNY_TO_OPENCV  # Anny's world -> camera: up on image up, left (+X) on turn @ camera x
    vertices, joints = V @ A.T, J @ A.T
    shift = BODY_CENTRE - joints[0]
    mesh = trimesh.Trimesh(vertices + shift, faces, process=False).subdivide()
    return np.asarray(mesh.vertices), np.asarray(mesh.faces), joints + shift, A[:, 0]


def smpl_landmark_vertices(rng) -> np.ndarray:
    """6890 vertices (SMPL count) around BODY_CENTRE, pelvis landmarks set to BODY_LEFT."""
    vertices = BODY_CENTRE + (rng.random((6890, 3)) - 0.5) * [0.5, 1.7, 0.3]
    for index in behave._PELVIS_LEFT:
        vertices[index] = BODY_CENTRE + 0.15 * BODY_LEFT + [0.0, 0.03, 0.0]
    for index in behave._PELVIS_RIGHT:
        vertices[index] = BODY_CENTRE - 0.15 * BODY_LEFT
    return vertices


def write_jpg_or_png(path, image) -> None:
    assert cv2.imwrite(str(path), image, [cv2.IMWRITE_JPEG_QUALITY, 100])


def mask_image(mask: np.ndarray) -> np.ndarray:
    return mask.astype(np.uint8) * 255


def write_frame(frame_dir, seq, rng, truth, world_to_cam) -> None:
    """One frame folder with k1 files, fits, and the truth it encodes into ``truth``."""
    ext = "jpg" if seq == SEQ_TRAIN else "png"
    spec = OBJECTS[seq]
    fit = behave.FIT_NAMES.get(seq.split("_")[2], seq.split("_")[2])
    (frame_dir / fit / "fit01").mkdir(parents=True)
    (frame_dir / "person" / "fit02").mkdir(parents=True)

    bgr = np.zeros((H, W, 3), np.uint8)
    bgr[:, : W // 2] = (0, 0, 255)  # red in the left half
    bgr[:, W // 2 :] = (255, 128, 0)
    write_jpg_or_png(frame_dir / f"k1.color.{ext}", bgr)
    depth_mm = rng.integers(400, 4000, (H, W)).astype(np.uint16)
    depth_mm[:5, :7] = 0  # no measurement
    assert cv2.imwrite(str(frame_dir / "k1.depth.png"), depth_mm)

    person = np.zeros((H, W), bool)
    person[PERSON_RECT] = True
    write_jpg_or_png(frame_dir / f"k1.person_mask.{ext}", mask_image(person))

    R_fit = Rotation.from_rotvec(spec["angle"]).as_matrix()
    with open(frame_dir / fit / "fit01" / f"{fit}_fit.pkl", "wb") as f:
        pickle.dump({"angle": np.array(spec["angle"]), "trans": np.array(spec["trans"])}, f)
    template = template_mesh(spec).vertices
    world = (template - template.mean(0)) @ R_fit.T + np.array(spec["trans"])
    R_cw, t_cw = world_to_cam
    truth.update(depth_mm=depth_mm, person=person, object_vertices_cam=world @ R_cw.T + t_cw)

    if seq == SEQ_TRAIN:
        full = np.zeros((H, W), bool)
        full[FULL_RECT] = True
        write_jpg_or_png(frame_dir / "k1.obj_rend_full.jpg", mask_image(full))
        visible = full.copy()
        visible[:, HIDDEN_COLUMNS] = False
    else:
        K = scaled_k(W / 2048.0)
        inside, _ = object_mask_full_expected(truth["object_vertices_cam"], K)
        visible = inside & (np.arange(W) < np.flatnonzero(inside.any(0)).mean())  # left half
        assert visible.sum() > 10
        keypoints = np.stack([np.arange(25) * 2.0, np.arange(25) * 1.5, np.arange(25) / 24.0], -1)
        (frame_dir / "k1.color.json").write_text(json.dumps({"body_joints": keypoints.ravel().tolist()}))
        truth["body25"] = keypoints
    mask_stem = "k1.obj_rend_mask" if seq == SEQ_TRAIN else "k1.obj_mask"
    write_jpg_or_png(frame_dir / f"{mask_stem}.{ext}", mask_image(visible))
    truth["object_mask"] = visible

    body, body_faces, joints, left = body_mesh((seq, frame_dir.name))
    body_world = (body - t_cw) @ R_cw  # inverse of world -> camera
    trimesh.Trimesh(body_world, body_faces, process=False).export(frame_dir / "person" / "fit02" / "person_fit.ply")
    with open(frame_dir / "person" / "fit02" / "person_fit.pkl", "wb") as f:
        pickle.dump({"pose": np.zeros(156), "betas": np.zeros(10), "trans": np.zeros(3)}, f)
    truth.update(human_vertices=body, human_faces=body_faces, human_joints=joints, body_left=left)


def scaled_k(s: float) -> np.ndarray:
    """BEHAVE k1 intrinsics after resizing by s: f s, (c + 0.5) s - 0.5 (pixel centres)."""
    fx, fy, cx, cy = (NATIVE_K[k] for k in ("fx", "fy", "cx", "cy"))
    return np.array([[fx * s, 0, (cx + 0.5) * s - 0.5], [0, fy * s, (cy + 0.5) * s - 0.5], [0, 0, 1]])


@pytest.fixture(scope="module")
def fixture(tmp_path_factory):
    """(root, truth): truth[(sequence, frame)] holds what each frame's files encode."""
    root = tmp_path_factory.mktemp("behave")
    return root, write_fixture(root)


def write_fixture(root):
    """Write the BEHAVE fixture under root; returns truth[(sequence, frame)]."""
    rng = np.random.default_rng(0)
    (root / "calibs" / "intrinsics" / "1").mkdir(parents=True)
    (root / "calibs" / "intrinsics" / "1" / "calibration.json").write_text(json.dumps({"color": NATIVE_K}))
    configs = {"Date01": (CONFIG_R, CONFIG_T), "Date03": (np.eye(3), np.zeros(3))}
    for date, (rotation, translation) in configs.items():
        (root / "calibs" / date / "config" / "1").mkdir(parents=True)
        (root / "calibs" / date / "config" / "1" / "config.json").write_text(
            json.dumps({"rotation": rotation.ravel().tolist(), "translation": translation.tolist()}))
    for seq, path in TEMPLATE_FILES.items():
        (root / "objects" / path).parent.mkdir(parents=True)
        template_mesh(OBJECTS[seq]).export(root / "objects" / path)

    truth = {}
    frames = {SEQ_TRAIN: ["t0003.000", "t0004.000"], SEQ_TEST: ["t0010.000"]}
    for seq, names in frames.items():
        rotation, translation = configs[seq[:6]]
        world_to_cam = (rotation.T, -rotation.T @ translation)
        for name in names:
            frame_dir = root / "sequences" / seq / name
            frame_dir.mkdir(parents=True)
            truth[(seq, name)] = {"world_to_cam": world_to_cam}
            write_frame(frame_dir, seq, rng, truth[(seq, name)], world_to_cam)
    # behave-dataset's sequence info (a file, not a frame): paths relative to the sequence
    # folder, or the capture machine's absolute ones, which the reader re-roots at calibs/
    capture = "/BS/capture/kindata/calibs"
    (root / "sequences" / SEQ_TRAIN / "info.json").write_text(json.dumps(
        {"config": f"{capture}/Date01/config", "intrinsic": f"{capture}/intrinsics", "cat": "boxlarge",
         "gender": "male", "empty": None, "kinects": [0, 1, 2, 3], "beta": None}))
    (root / "sequences" / SEQ_TEST / "info.json").write_text(json.dumps(
        {"config": "../../calibs/Date03/config", "intrinsic": "../../calibs/intrinsics", "cat": "chairwood",
         "gender": "female", "empty": None, "kinects": [0, 1, 2, 3], "beta": None}))
    return truth


def ref_of(seq: str, frame: str) -> behave.FrameRef:
    return behave.FrameRef(seq, frame, seq.split("_")[2])


@pytest.fixture(scope="module")
def frames(fixture):
    """Every fixture frame read at the fixture's own size."""
    root, truth = fixture
    return {key: behave.read_frame(root, ref_of(*key), size=(W, H)) for key in truth}


# ---------------------------------------------------------------------------------------------
# Splits and listing


def test_split_by_date_rule(fixture):
    root, _ = fixture
    assert behave.list_frames(root, "train") == [
        behave.FrameRef(SEQ_TRAIN, "t0003.000", "boxlarge"), behave.FrameRef(SEQ_TRAIN, "t0004.000", "boxlarge")]
    assert behave.list_frames(root, "test") == [behave.FrameRef(SEQ_TEST, "t0010.000", "chairwood")]
    assert behave.list_frames(root, "val") == []
    with pytest.raises(ValueError, match="unknown split"):
        behave.list_frames(root, "dev")


def test_split_file_overrides_rule_and_skips_missing_sequences(fixture, tmp_path):
    root, _ = fixture
    local = tmp_path / "behave"
    shutil.copytree(root, local)
    listed = {"train": [SEQ_TEST, "Date02_Sub02_stool"], "test": [SEQ_TRAIN]}
    (local / "split.json").write_text(json.dumps(listed))
    assert behave.split_sequences(local) == {"train": [SEQ_TEST], "val": [], "test": [SEQ_TRAIN]}
    (local / "split.json").write_text(json.dumps({"train": []}))
    with pytest.raises(behave.BehaveFormatError, match="split.json"):
        behave.split_sequences(local)
    (local / "split.json").write_text(json.dumps({"train": SEQ_TEST, "test": [SEQ_TRAIN]}))  # a name, not a list
    with pytest.raises(behave.BehaveFormatError, match="split.json: expected lists of sequence names"):
        behave.split_sequences(local)


def test_hidden_folders_are_not_sequences_and_a_stray_folder_is_named(fixture, tmp_path):
    root, _ = fixture
    local = tmp_path / "behave"
    shutil.copytree(root, local)
    (local / "sequences" / ".ipynb_checkpoints").mkdir()
    assert behave.split_sequences(local) == behave.split_sequences(root)
    stray = local / "sequences" / "backup"
    stray.mkdir()
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{stray}: ") + ".*not a BEHAVE sequence name"):
        behave.list_frames(local, "train")


def test_a_test_sequence_list_replaces_the_test_split_and_leaves_train(fixture, tmp_path):
    root, _ = fixture
    chore = tmp_path / "split.json"
    chore.write_text(json.dumps({"seqs": [f"/data/behave/sequences/{SEQ_TRAIN}", "Date03_Sub99_stool_sit"]}))
    tests = behave.read_test_sequences(chore)
    assert tests == [SEQ_TRAIN, "Date03_Sub99_stool_sit"]  # CHORE's paths, by their last part
    split = behave.split_sequences(root, tests)
    assert split["test"] == [SEQ_TRAIN] and SEQ_TRAIN not in split["train"] + split["val"]  # absent ones skipped
    assert SEQ_TEST in split["train"] + split["val"]
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"sequences": []}))
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{bad}: expected a list of sequence names")):
        behave.read_test_sequences(bad)


def test_native_visibility_is_chores_at_the_masks_own_size(fixture):
    root, _ = fixture
    folder = ref_of(SEQ_TRAIN, "t0003.000").folder(root)
    assert behave.native_visibility(folder) == 120 / 192
    assert behave.has_full_mask(root, ref_of(SEQ_TRAIN, "t0003.000"))
    assert not behave.has_full_mask(root, ref_of(SEQ_TEST, "t0010.000"))


def test_val_is_every_tenth_train_sequence(tmp_path):
    names = [f"Date0{1 + i % 2}_Sub{i:02d}_yogaball" for i in range(21)] + ["Date03_Sub01_stool"]
    for name in names:
        (tmp_path / "sequences" / name).mkdir(parents=True)
    train_sorted = sorted(n for n in names if not n.startswith("Date03"))
    split = behave.split_sequences(tmp_path)
    assert split["val"] == [train_sorted[9], train_sorted[19]]
    assert split["train"] == [n for i, n in enumerate(train_sorted) if i not in (9, 19)]
    assert split["test"] == ["Date03_Sub01_stool"]


def test_object_name_is_parsed_from_the_sequence_name():
    assert behave.parse_sequence_name("Date04_Sub05_boxlong") == ("Date04", "boxlong")
    assert behave.parse_sequence_name("Date03_Sub04_chairwood_hand") == ("Date03", "chairwood")
    with pytest.raises(behave.BehaveFormatError, match="Date01_Sub01_sofa: unknown object"):
        behave.parse_sequence_name("Date01_Sub01_sofa")
    with pytest.raises(behave.BehaveFormatError, match="not a BEHAVE sequence name"):
        behave.parse_sequence_name("misc_folder")


# ---------------------------------------------------------------------------------------------
# Frame contents


def test_frames_pass_the_schema_check_with_their_absent_fields(frames):
    assert behave.ALWAYS_ABSENT == {"human_root_R", "human_root_t", "human_bone_R", "human_phenotypes",
                                    "human_joints", "human_keypoints3d", "shape_index", "interaction"}
    assert behave.absent_fields() == behave.ALWAYS_ABSENT
    for (seq, name), frame in frames.items():
        absent = behave.absent_fields(frame)
        expected = behave.ALWAYS_ABSENT | ({"human_keypoints2d"} if seq == SEQ_TRAIN else set())
        assert absent == expected
        check_frame(frame, {**SIZES, "V": 54848}, absent, where=f"{seq}/{name}")
        assert frame["image"].dtype == np.uint8 and frame["human_mask"].dtype == bool
        assert frame["K"].dtype == np.float32 and frame["category"].dtype == np.int16


def test_intrinsics_are_scaled_to_the_output_size(fixture, frames):
    root, _ = fixture
    np.testing.assert_allclose(frames[(SEQ_TEST, "t0010.000")]["K"], scaled_k(W / 2048), rtol=1e-6)
    frame = behave.read_frame(root, ref_of(SEQ_TEST, "t0010.000"))  # default 320 x 240
    assert frame["image"].shape == (240, 320, 3)
    np.testing.assert_allclose(frame["K"], scaled_k(320 / 2048), rtol=1e-6)


def test_extrinsics_are_the_inverse_of_the_k1_config(frames):
    test_frame, train_frame = frames[(SEQ_TEST, "t0010.000")], frames[(SEQ_TRAIN, "t0003.000")]
    np.testing.assert_allclose(test_frame["R_cw"], np.eye(3))
    np.testing.assert_allclose(test_frame["t_cw"], np.zeros(3))
    # Camera centre in the world = the config translation.
    R_cw, t_cw = train_frame["R_cw"].astype(np.float64), train_frame["t_cw"].astype(np.float64)
    np.testing.assert_allclose(-R_cw.T @ t_cw, CONFIG_T, atol=1e-6)
    np.testing.assert_allclose(R_cw, CONFIG_R.T, atol=1e-6)


@pytest.mark.parametrize("seq", [SEQ_TRAIN, SEQ_TEST])
def test_object_pose_reproduces_behave_fit_and_box(frames, fixture, seq):
    _, truth = fixture
    key = next(k for k in truth if k[0] == seq)
    frame = frames[key]
    template = template_mesh(OBJECTS[seq]).vertices
    canonical = template - (template.min(0) + template.max(0)) / 2  # AABB-centred
    fitted = canonical @ frame["object_R"].T.astype(np.float64) + frame["object_t"]
    np.testing.assert_allclose(fitted, truth[key]["object_vertices_cam"], atol=1e-5)

    R_cw, t_cw = truth[key]["world_to_cam"]
    spec = OBJECTS[seq]
    R_fit = Rotation.from_rotvec(spec["angle"]).as_matrix()
    aabb_centre_world = R_fit @ (np.array(spec["offset"]) - template.mean(0)) + spec["trans"]
    np.testing.assert_allclose(frame["object_box_center"], R_cw @ aabb_centre_world + t_cw, atol=1e-5)
    np.testing.assert_allclose(frame["object_box_center"], frame["object_t"], atol=1e-5)
    np.testing.assert_allclose(frame["object_box_dims"], spec["extents"], atol=1e-5)
    np.testing.assert_allclose(frame["object_box_R"], R_cw @ R_fit, atol=1e-6)
    assert frame["category"] == category_id(seq.split("_")[2])


def test_template_is_centred_on_its_aabb_with_the_fit_offset(fixture):
    root, _ = fixture
    template = behave.read_template(root, "boxlarge")
    raw = template_mesh(OBJECTS[SEQ_TRAIN]).vertices
    np.testing.assert_allclose(template.vertices.min(0), -template.vertices.max(0), atol=1e-12)
    np.testing.assert_allclose(template.vertices + template.fit_offset, raw - raw.mean(0), atol=1e-6)  # ply: float32
    assert np.linalg.norm(template.fit_offset) > 0.01  # the fixture does tell the two apart


def test_shipped_full_mask_gives_behave_visibility(frames, fixture):
    _, truth = fixture
    frame = frames[(SEQ_TRAIN, "t0003.000")]
    full = np.zeros((H, W), bool)
    full[FULL_RECT] = True
    np.testing.assert_array_equal(frame["object_mask_full"], full)
    np.testing.assert_array_equal(frame["object_mask"], truth[(SEQ_TRAIN, "t0003.000")]["object_mask"])
    assert frame["visibility"] == pytest.approx(120 / 192)


def test_full_mask_includes_every_visible_pixel(local_frame):
    root, ref = local_frame
    smaller = np.zeros((H, W), bool)
    smaller[20:28, 30:36] = True  # 48 of the 120 visible pixels
    write_jpg_or_png(ref.folder(root) / "k1.obj_rend_full.jpg", mask_image(smaller))
    frame = behave.read_frame(root, ref, size=(W, H))
    np.testing.assert_array_equal(frame["object_mask_full"], smaller | frame["object_mask"])
    assert frame["visibility"] == 1.0  # the shipped full mask lies inside the visible one


def test_ray_cast_full_mask_is_the_projected_template(frames, fixture):
    _, truth = fixture
    key = (SEQ_TEST, "t0010.000")
    frame = frames[key]
    inside, near = object_mask_full_expected(truth[key]["object_vertices_cam"], scaled_k(W / 2048))
    full = frame["object_mask_full"]
    assert np.all(full[inside]) and not np.any(full[~near])
    np.testing.assert_array_equal(frame["object_mask"], truth[key]["object_mask"])
    assert frame["visibility"] == pytest.approx(frame["object_mask"].sum() / full.sum())
    assert 0.2 < frame["visibility"] < 0.8


def test_visibility_threshold_skips_frames(fixture):
    root, _ = fixture
    train, test = ref_of(SEQ_TRAIN, "t0003.000"), ref_of(SEQ_TEST, "t0010.000")
    v_test = behave.frame_visibility(root, test, size=(W, H))
    assert behave.frame_visibility(root, train, size=(W, H)) == pytest.approx(0.625)
    assert behave.read_frame(root, train, size=(W, H), visibility_threshold=0.7) is None
    assert behave.read_frame(root, train, size=(W, H), visibility_threshold=0.6) is not None
    threshold = (v_test + 0.625) / 2
    kept = behave.filter_visible(root, [train, test], threshold, size=(W, H))
    assert kept == ([train] if v_test < 0.625 else [test])


def test_images_masks_and_depth(fixture, frames):
    root, truth = fixture
    key = (SEQ_TRAIN, "t0004.000")
    frame = frames[key]
    expected_rgb = np.zeros((H, W, 3))
    expected_rgb[:, : W // 2] = (255, 0, 0)
    expected_rgb[:, W // 2 :] = (0, 128, 255)
    assert np.abs(frame["image"] - expected_rgb).mean() < 3.0  # JPEG, RGB order
    np.testing.assert_array_equal(frame["human_mask"], truth[key]["person"])
    depth_mm = truth[key]["depth_mm"]
    np.testing.assert_allclose(frame["depth"], depth_mm / 1000.0, rtol=1e-6)
    assert frame["depth"][0, 0] == 0.0
    # 5x upsampling: nearest neighbour repeats every pixel in a 5 x 5 block.
    large = behave.read_frame(root, ref_of(*key))
    np.testing.assert_allclose(large["depth"], np.repeat(np.repeat(depth_mm, 5, 0), 5, 1) / 1000.0, rtol=1e-6)
    assert large["human_mask"].sum() == 25 * truth[key]["person"].sum()


def test_human_vertices_and_upright_box(fixture, frames):
    """read_frame alone: the fit's own vertices (any topology) and an upright box without a heading
    (the fit is not SMPL's, whose pelvis landmarks would give it one)."""
    _, truth = fixture
    for key, frame in frames.items():
        assert frame["human_vertices"].shape == (54848, 3)
        np.testing.assert_allclose(frame["human_vertices"], truth[key]["human_vertices"], atol=1e-5)
        vertices = frame["human_vertices"].astype(np.float64)
        centre, dims, R = (frame[f"human_box_{k}"].astype(np.float64) for k in ("center", "dims", "R"))
        assert points_in_box(vertices, centre, dims, R, tolerance=1e-5).all()
        local = vertices @ R
        np.testing.assert_allclose(local.max(0) - local.min(0), dims, atol=1e-5)
        np.testing.assert_allclose(R[:, 2], [0.0, -1.0, 0.0], atol=1e-7)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-6)
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-6)
        np.testing.assert_allclose(R[:, 0], [1.0, 0.0, 0.0], atol=1e-7)  # no heading without a registration


def test_smpl_pelvis_landmarks_give_the_upright_box_its_heading():
    vertices = smpl_landmark_vertices(np.random.default_rng(0))
    R = behave.upright_box_rotation(vertices)
    np.testing.assert_allclose(R[:, 0], BODY_LEFT, atol=1e-6)  # box x = the body's left
    # The body faces -y of its box: for a body whose left is camera +x, towards the camera.
    np.testing.assert_allclose(-R[:, 1], np.cross(BODY_LEFT, [0.0, -1.0, 0.0]), atol=1e-6)


def test_upright_box_without_smpl_topology_has_no_yaw():
    vertices = np.random.default_rng(1).random((100, 3))
    np.testing.assert_allclose(behave.upright_box_rotation(vertices),
                               [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)


@pytest.fixture(scope="module")
def registered(fixture):
    """register_block on each fixture sequence at the dataset stage's default 150 steps."""
    root, truth = fixture
    blocks = behave.registration_blocks([ref_of(*key) for key in sorted(truth)])
    return {(ref.sequence, ref.frame): reg for block in blocks
            for ref, reg in zip(block, behave.register_block((root, block, 150)))}


def test_registration_blocks_are_runs_of_one_sequence():
    refs = [ref_of(SEQ_TRAIN, f"t{i:04d}.000") for i in range(behave.REGISTRATION_BLOCK + 3)] + [ref_of(SEQ_TEST, "t0001.000")]
    blocks = behave.registration_blocks(refs)
    assert [len(b) for b in blocks] == [behave.REGISTRATION_BLOCK, 3, 1]
    assert [r for b in blocks for r in b] == refs
    with pytest.raises(ValueError, match="at most"):
        behave.register_block(("root", refs[:2] + refs[-1:], 10))


@pytest.mark.slow
def test_a_registered_frame_has_the_anny_body_its_joints_and_its_heading(fixture, registered):
    """The body of another topology registered to Anny: the registered body in the synthetic
    frames' layout, its joints on the truth's, the box turned to the body's heading around the
    fit's own vertices, the residual beside it; the train sequence's second frame warm-started."""
    root, truth = fixture
    for key, reg in registered.items():
        frame = behave.read_frame(root, ref_of(*key), size=(W, H), registration=reg)
        check_frame(frame, {**SIZES, "V": 13718, "J": 21}, behave.REGISTERED_ABSENT | behave.absent_fields(frame),
                    where=str(key))
        errors = np.linalg.norm(frame["human_joints"] - truth[key]["human_joints"], axis=1)
        assert errors.mean() < 0.035 and errors.max() < 0.08, (key, errors)  # metres
        assert 0 < frame[behave.REGISTRATION_RESIDUAL] < 2.0  # cm
        R = frame["human_box_R"].astype(np.float64)
        np.testing.assert_allclose(R[:, 2], [0.0, -1.0, 0.0], atol=1e-7)
        assert R[:, 0] @ truth[key]["body_left"] > np.cos(np.deg2rad(10.0)), key  # the body's heading
        centre, dims = frame["human_box_center"].astype(np.float64), frame["human_box_dims"].astype(np.float64)
        assert points_in_box(truth[key]["human_vertices"], centre, dims, R, tolerance=1e-4).all()
        from hoi_pipeline.human.anny_body import get_body

        assert frame["human_vertices"].shape == (13718, 3) and int(get_body().faces.max()) == 13717
    assert [registered[(SEQ_TRAIN, f)]["warm"] for f in ("t0003.000", "t0004.000")] == [False, True]
    assert not registered[(SEQ_TEST, "t0010.000")]["warm"]
    item = (root, ref_of(SEQ_TEST, "t0010.000"), (W, H), 3, False, registered[(SEQ_TEST, "t0010.000")])
    stored = behave.read_frame_for_store(item)
    assert int(stored["shape_index"]) == 3 and stored["human_joints"].shape == (21, 3)


def test_openpose_keypoints_map_to_coco_order(fixture, frames):
    root, truth = fixture
    key = (SEQ_TEST, "t0010.000")
    body25 = truth[key]["body25"]
    frame = frames[key]
    # COCO index <- BODY_25 index, by name: nose, left eye, left shoulder, right shoulder,
    # left hip, right ankle, left big toe, right heel.
    for coco, openpose in [(0, 0), (1, 16), (5, 5), (6, 2), (11, 12), (16, 11), (17, 19), (22, 24)]:
        np.testing.assert_allclose(frame["human_keypoints2d"][coco], body25[openpose, :2], atol=1e-5)
        assert frame["human_keypoints2d_score"][coco] == pytest.approx(body25[openpose, 2])
    large = behave.read_frame(root, ref_of(*key))  # 5x: u -> 5 (u + 0.5) - 0.5
    np.testing.assert_allclose(large["human_keypoints2d"][1], 5 * (body25[16, :2] + 0.5) - 0.5, atol=1e-4)


# ---------------------------------------------------------------------------------------------
# Errors


@pytest.fixture
def local_frame(fixture, tmp_path):
    """A private copy of the fixture and its Date01 frame, to break."""
    root, _ = fixture
    local = tmp_path / "behave"
    shutil.copytree(root, local)
    return local, ref_of(SEQ_TRAIN, "t0003.000")


@pytest.mark.parametrize("relative", [
    "k1.depth.png", "k1.color.jpg", "k1.person_mask.jpg", "person/fit02/person_fit.ply",
    "boxlarge/fit01/boxlarge_fit.pkl", "k1.obj_rend_mask.jpg",
])
def test_missing_frame_file_is_named(local_frame, relative):
    root, ref = local_frame
    path = ref.folder(root) / relative
    assert behave.missing_frame_files(root, [ref]) == []
    path.unlink()
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{path}: missing")):
        behave.read_frame(root, ref, size=(W, H))
    assert behave.missing_frame_files(root, [ref]) == [path]  # found up front, by stat alone


def test_missing_and_empty_frame_files_are_listed_in_frame_order(local_frame):
    root, ref = local_frame
    other = ref_of(SEQ_TEST, "t0010.000")
    mask = other.folder(root) / "k1.obj_mask.png"
    mask.unlink()  # no object mask under either name, .png nor .jpg: named by the first, its .jpg
    (ref.folder(root) / "k1.depth.png").write_bytes(b"")
    assert behave.missing_frame_files(root, [ref, other]) == [
        ref.folder(root) / "k1.depth.png", other.folder(root) / "k1.obj_rend_mask.jpg"]


def test_fits_are_read_under_the_converted_name_first_then_the_object_name(local_frame):
    root, _ = local_frame
    chair = ref_of(SEQ_TEST, "t0010.000")
    converted = chair.folder(root) / "chair" / "fit01" / "chair_fit.pkl"
    assert chair.object_fit(root) == converted
    raw = chair.folder(root) / "chairwood" / "fit01" / "chairwood_fit.pkl"
    raw.parent.mkdir(parents=True)
    raw.write_bytes(b"garbage")  # both present: the converted one is read, as behave-dataset does
    assert behave.read_frame(root, chair, size=(W, H))["object_t"] is not None
    converted.rename(converted.with_name("moved.pkl"))
    assert chair.object_fit(root) == raw
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{raw}: not a readable pickle")):
        behave.read_frame(root, chair, size=(W, H))
    raw.unlink()  # neither: named where behave-dataset looks first
    assert behave.missing_frame_files(root, [chair]) == [converted]


def test_calibration_folders_follow_the_sequence_info(local_frame):
    root, ref = local_frame
    config, intrinsic = behave.calibration_folders(root, SEQ_TRAIN)  # absolute capture paths, re-rooted
    assert (config, intrinsic) == (root / "calibs" / "Date01" / "config", root / "calibs" / "intrinsics")
    before = behave.read_frame(root, ref, size=(W, H))
    elsewhere = root / "calibration" / "Date01"
    shutil.move(root / "calibs" / "Date01" / "config", elsewhere)
    info = root / "sequences" / SEQ_TRAIN / "info.json"
    info.write_text(json.dumps({**json.loads(info.read_text()), "config": "../../calibration/Date01"}))
    assert behave.calibration_folders(root, SEQ_TRAIN)[0] == root / "sequences" / SEQ_TRAIN / "../../calibration/Date01"
    after = behave.read_frame(root, ref, size=(W, H))
    np.testing.assert_array_equal(after["R_cw"], before["R_cw"])
    np.testing.assert_array_equal(after["t_cw"], before["t_cw"])
    info.write_text("[1, 2]")
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{info}: expected a JSON object")):
        behave.read_frame(root, ref, size=(W, H))


def test_missing_calibration_and_template_are_named(local_frame):
    root, ref = local_frame
    template = root / "objects" / "boxlarge" / "boxlarge_f1000.ply"
    template.unlink()
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{template}: missing")):
        behave.read_frame(root, ref)
    calibration = root / "calibs" / "intrinsics" / "1" / "calibration.json"
    calibration.unlink()
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{calibration}: missing")):
        behave.read_frame(root, ref)


@pytest.mark.parametrize("relative, content, message", [
    ("k1.color.jpg", b"not a jpeg", "not a readable image"),
    ("boxlarge/fit01/boxlarge_fit.pkl", b"garbage", "not a readable pickle"),
    ("person/fit02/person_fit.ply", b"ply\nformat nonsense\n", "not a readable mesh"),
])
def test_corrupt_frame_file_is_named(local_frame, relative, content, message):
    root, ref = local_frame
    path = ref.folder(root) / relative
    path.write_bytes(content)
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{path}: {message}")):
        behave.read_frame(root, ref, size=(W, H))


def _nan_in_mesh(path):
    mesh = trimesh.load(path, process=False, force="mesh")
    vertices = np.array(mesh.vertices)
    vertices[0] = np.nan
    trimesh.Trimesh(vertices, mesh.faces, process=False).export(path)


def _nan_in_fit(path):
    fit = pickle.loads(path.read_bytes())
    fit["angle"] = [float("nan"), 0.0, 0.0]
    path.write_bytes(pickle.dumps(fit))


def _nan_in_calibration(path):
    path.write_text(json.dumps({"color": dict(NATIVE_K, fx=float("nan"))}))  # json writes NaN


@pytest.mark.parametrize("where, damage, what", [
    ("frame", ("person/fit02/person_fit.ply", _nan_in_mesh), "vertex coordinates"),
    ("frame", ("boxlarge/fit01/boxlarge_fit.pkl", _nan_in_fit), "'angle' and 'trans'"),
    ("root", ("objects/boxlarge/boxlarge_f1000.ply", _nan_in_mesh), "vertex coordinates"),
    ("root", ("calibs/intrinsics/1/calibration.json", _nan_in_calibration), "'color' fx, fy, cx, cy"),
])
def test_non_finite_values_in_a_file_are_refused_naming_it(local_frame, where, damage, what):
    root, ref = local_frame
    relative, write = damage
    path = (ref.folder(root) if where == "frame" else root) / relative
    write(path)
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{path}: {what}: ") + r"\d+ non-finite value"):
        behave.read_frame(root, ref, size=(W, H))


@pytest.mark.parametrize("relative, image", [
    ("k1.depth.png", np.zeros((576, 640), np.uint16)),  # a raw Kinect depth map, not registered to colour
    ("k1.person_mask.jpg", np.zeros((W, W), np.uint8)),
    ("k1.obj_rend_mask.jpg", np.zeros((W, W), np.uint8)),
])
def test_masks_and_depth_of_another_aspect_than_the_colour_camera_are_refused(local_frame, relative, image):
    root, ref = local_frame
    path = ref.folder(root) / relative
    assert cv2.imwrite(str(path), image)
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{path}: {image.shape[1]}x{image.shape[0]} does "
                                                                 "not have the aspect")):
        behave.read_frame(root, ref, size=(W, H))


def test_a_body_mesh_of_any_topology_is_read(local_frame):
    root, ref = local_frame
    path = ref.folder(root) / "person" / "fit02" / "person_fit.ply"
    trimesh.creation.icosphere(3).export(path)
    assert behave.read_frame(root, ref, size=(W, H))["human_vertices"].shape == (642, 3)


def test_bad_calibration_and_depth_formats_are_named(local_frame):
    root, ref = local_frame
    depth = ref.folder(root) / "k1.depth.png"
    assert cv2.imwrite(str(depth), np.zeros((H, W), np.uint8))
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{depth}: expected a one-channel uint16")):
        behave.read_frame(root, ref, size=(W, H))
    calibration = root / "calibs" / "intrinsics" / "1" / "calibration.json"
    calibration.write_text(json.dumps({"color": {"fx": 1.0}}))
    with pytest.raises(behave.BehaveFormatError, match=re.escape(f"{calibration}: expected 'color'")):
        behave.read_frame(root, ref, size=(W, H))
    calibration.write_text(json.dumps({"color": dict(NATIVE_K, width=2048, height=2048)}))
    with pytest.raises(behave.BehaveFormatError, match="does not have the aspect"):
        behave.read_frame(root, ref, size=(W, H))


@pytest.mark.parametrize("relative, what", [
    ("k1.color.jpg", "a JPEG without its end-of-image marker FF D9"),
    ("k1.depth.png", "a PNG without its closing IEND chunk"),
])
def test_an_image_cut_short_is_refused_naming_the_file_and_the_frame(local_frame, relative, what):
    root, ref = local_frame
    path = ref.folder(root) / relative
    whole = path.read_bytes()
    path.write_bytes(whole[:-40])  # a copy cut off: libjpeg only warns and fills the rest in
    with pytest.raises(behave.BehaveFormatError, match=re.escape(
            f"{path}: truncated: {what} (frame {ref.sequence}/{ref.frame})")):
        behave.read_frame(root, ref, size=(W, H))
    path.write_bytes(whole + b"\0" * 16)  # zero padding after the end marker is a whole file
    behave.read_frame(root, ref, size=(W, H))


def test_the_dataset_stage_refuses_a_cut_short_frame_before_storing_it(tmp_path_factory):
    from hoi_pipeline.engine.errors import StageFailed
    from tests.conftest import Project

    root = tmp_path_factory.mktemp("behave-root-cut")
    write_fixture(root)
    colour = root / "sequences" / SEQ_TRAIN / "t0004.000" / "k1.color.jpg"
    colour.write_bytes(colour.read_bytes()[:-40])
    sets = ["dataset.source=behave", f"dataset.root={root}", "dataset.image_width=64", "dataset.image_height=48",
            "dataset.n_train=-1", "dataset.n_val=-1", "dataset.n_test=-1", "dataset.registration_steps=5"]
    p = Project(tmp_path_factory.mktemp("behave-cache-cut"))
    with pytest.raises(StageFailed, match=re.escape(f"{colour}: truncated: a JPEG without its end-of-image marker")):
        p.run("dataset", sets=sets)
    assert not [d for d in (p.cache / "dataset").iterdir() if not d.name.startswith(".")]  # nothing committed
