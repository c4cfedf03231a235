"""Stage `dataset`: the frames every other stage trains and is scored on, and the shapes table.

Store layout (data.zarr; per-frame fields in hoi_pipeline/data/schema.py):

    shapes/vertices (Vtot, 3) float32, shapes/faces (Ftot, 3) int32    object canonical frame, m
    shapes/vertex_offsets, shapes/face_offsets (S + 1,) int64         ragged rows
    shapes/category (S,) int16, shapes/split (S,) int8, shapes/shape_id (S,) str
    body/faces (F, 3) int32                                           topology of human_vertices
    <split>/<field> (N, ...)                                          one row per frame
    <split>/attempts (N,) int16                                       compositions tried per frame
    <split>/human_registration_residual_cm (N,) float32               behave: the body registration's
                                                                      residual (data/behave.py)

With source=behave every frame's body fit (SMPL-H, or any other topology) is registered to Anny
before the frames are read (data/behave.py register_block, human/registration.py): human_vertices,
human_joints and human_keypoints3d are the registered Anny body's, body/faces Anny's, as for the
synthetic frames; the human box's heading is the registered body's.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from hoi_pipeline.engine.errors import ConfigError, MissingInputError
from hoi_pipeline.engine.params import param

VERSION = 1
SOURCES = ("synthetic", "behave", "images")
# Frames per zarr chunk: fixed, so that the unhashed chunk_size (frames per task) cannot change
# the stored bytes.
FRAME_CHUNK = 8


@dataclass(frozen=True)
class Params:
    source: str = param("synthetic", help="synthetic (the generator) | behave (a BEHAVE root) | images (a folder of "
                        "your own photos: the test split, image and K only, no ground truth; hoi_pipeline/data/photos.py)")
    root: str = param("", path=True, help="the BEHAVE root (source=behave) or the folder of photos (source=images)")
    extra_shapes: str = param("", path=True, help="folder of meshes or ShapeNetCore root: extra shape-prior training shapes")
    extra_shapes_up: str = param("z", omit_default=True, help="up axis of extra_shapes' mesh files: z, or y (glTF, "
                                 "most exporters); ShapeNetCore v2 is read as Y-up in any case")
    extra_shapes_largest_side: float = param(0.0, omit_default=True, help="scale each extra mesh to this largest "
                                             "side, m (0: keep the file's units, which must then be metres)")
    n_train: int = param(40, minimum=-1, help="training frames (behave and images: at most this many; -1 = all)")
    n_val: int = param(8, minimum=-1, help="validation frames, for choosing settings (behave: at most; -1 = all)")
    n_test: int = param(20, minimum=-1, help="test frames, of shapes and people no training frame has (behave and "
                        "images: at most; -1 = all)")
    shapes_per_category: int = param(2, minimum=1, help="train shapes per category; val and test get a quarter "
                                     "(at least 1)")
    image_width: int = param(320, minimum=32, help="pixels; the crops and the detector input are resized from it")
    image_height: int = param(240, minimum=24, help="pixels (4:3 with image_width)")
    max_tries: int = param(30, minimum=1, help="scene compositions tried per shape (the drawn one, then 2 fallbacks)")
    min_visibility: float = param(0.0, help="behave: skip frames less visible than this (BEHAVE's standard test: 0.3)")
    test_sequences: str = param("", path=True, omit_default=True,
                                help="behave: a JSON file naming the test sequences: CHORE's split file (key 'seqs') "
                                "or {'test': [...]}; empty: the root's split.json, else the Date03 rule")
    full_masks: str = param("render", omit_default=True,
                            help="behave: render (object_mask_full is BEHAVE's k1.obj_rend_full where shipped, else "
                            "our ray cast of the fitted template) | required (CHORE's protocol: only frames with "
                            "k1.obj_rend_full, skipped ones counted in the summary, and the visibility computed at "
                            "the masks' native resolution)")
    cameras: str = param("orbit", omit_default=True, help="synthetic: orbit (each frame's camera at a random distance, "
                         "elevation and azimuth) | rig (a fixed height, distance and pitch, as in a capture studio) | "
                         "world (the variety of cameras people are photographed with: field of view, sensor aspect, "
                         "distance, height, pitch, roll, and the person anywhere in the frame, sometimes cut by the "
                         "border; the world_* ranges, hoi_pipeline/data/viewpoints.py WorldCameras)")
    rig_height: float = param(1.5, omit_default=True, help="cameras=rig: camera height above the floor, m")
    rig_distance: float = param(3.0, omit_default=True, help="cameras=rig: horizontal distance to the capture centre, m")
    rig_look_height: float = param(0.8, omit_default=True, help="cameras=rig: height of the point looked at, m")
    rig_area: float = param(0.6, omit_default=True, help="cameras=rig: radius of the capture area the scenes land in, m")
    world_hfov: tuple[float, ...] = param((40.0, 90.0), omit_default=True,
                                          help="cameras=world: (min, max) horizontal field of view of the sensor, "
                                          "degrees: phone main cameras (about 70) to short tele and wide "
                                          "lenses. The image stays image_width x image_height (4:3): every stage "
                                          "reads one image size per split and data/photos.py brings a photo of any "
                                          "aspect to it by a centre crop, so a sensor of another aspect (4:3, 3:2, "
                                          "16:9, 1:1 or portrait 3:4, drawn per frame) is stored as that crop and "
                                          "sees less than this across when wider than 4:3")
    world_distance: tuple[float, ...] = param((1.5, 6.0), omit_default=True,
                                              help="cameras=world: (min, max) horizontal distance from the camera to "
                                              "the scene's centre (between the body's root and the object), m: arm's "
                                              "length to across a room")
    world_height: tuple[float, ...] = param((0.3, 2.5), omit_default=True,
                                            help="cameras=world: (min, max) camera height above the floor, m: a "
                                            "camera on the floor or a table to one held overhead or on a shelf")
    world_pitch: tuple[float, ...] = param((-30.0, 60.0), omit_default=True,
                                           help="cameras=world: (min, max) pitch of the optical axis below the "
                                           "horizontal, degrees (negative: looking up); it follows from the "
                                           "height, the distance and where the scene lands in the frame, and a "
                                           "camera outside this range is drawn again")
    world_roll: float = param(5.0, omit_default=True, help="cameras=world: largest absolute roll about the optical "
                              "axis, degrees: a hand-held camera held roughly level")
    light_elevation: tuple[float, ...] = param((25.0, 75.0), omit_default=True,
                                               help="synthetic: (min, max) elevation of the directional light above "
                                               "the horizon, degrees; lower lights cast longer shadows and shade "
                                               "the bodies' sides")
    background_cells: int = param(5, minimum=2, omit_default=True,
                                  help="synthetic: rows of the grid of random tonal blobs over the background's "
                                  "gradient (columns one more): 5 gives soft low-frequency blobs; more gives a "
                                  "busier backdrop, with edges and colour changes behind the person as a room "
                                  "has")
    appearance: str = param("plain", omit_default=True,
                            help="synthetic: the look of the frames (hoi_pipeline/data/appearance.py). plain: one "
                            "material per mesh (a colour, plain, checker or stripes), one white light with white "
                            "ambient, the tonal-blob backdrop. varied: 1-3 lights of random direction, warm to cool "
                            "white tint and strength, each with its shadow, and tinted ambient; floors, objects "
                            "and backdrops in random colours with noise at several scales, gradients, stripes, "
                            "bands and checkers at random periods and orientations; skin tones of the Monk scale "
                            "and clothes (an upper and a lower garment, sleeves and legs of random length); "
                            "then camera effects on the image only (blur or motion blur, Gaussian or Poisson "
                            "noise, white balance, gain and gamma, JPEG at quality 30-95), so that a network "
                            "trained on the frames cannot learn one look; the scenes, cameras, masks and depth are plain's of the same seed. "
                            "light_elevation bounds every light, background_cells is the fewest rows of the "
                            "backdrop's blob layers")
    interactions: str = param("contact", omit_default=True,
                              help="synthetic: which interactions the frames compose (hoi_pipeline/data/scene.py "
                              "BEHAVE_MIX). contact: the category's own only (sit, carry, push, touch, hold a ball, "
                              "stand on or hold a mat), the object always touching the body. behave: BEHAVE's "
                              "others too, so that the networks see the object untouched and touched by the feet "
                              "or the whole body: of every category's compositions 15 % nearby (the object on the "
                              "floor 0.3-1.5 m away at a random bearing and turn, the person standing, walking or "
                              "looking, at least 10 cm clear of it); of the balls' 30 % kicked (on the floor "
                              "against one foot, the other planted); of a flat mat's 20 % knelt on (knees and "
                              "shins on it) and 20 % lain on (back or front); the rest as contact. The frames' "
                              "interaction id then also takes nearby and kick (data/categories.py "
                              "INTERACTION_KINDS)")
    seed: int = param(0, help="seeds every draw: shapes, people, poses, cameras, looks (detector_frames and "
                      "placement_frames use 1 and 2, so they share nothing with these frames)")
    registration_steps: int = param(150, minimum=1,
                                    help="behave: Adam steps of the fit of Anny's pose and phenotypes to each GT body "
                                    "mesh (human/registration.py) from a cold start, whose rigid fit takes min(40, "
                                    "this) per heading; a frame warm-started from the previous one of its sequence "
                                    "takes half as many. 150: a posed Anny body of another topology comes back to "
                                    "2.3 cm mean joint error (docs/human.md); the tests set a few to stay fast")
    chunk_size: int = param(8, hashed=False, minimum=1, help="frames per task")


_RIG_FIELDS = ("rig_height", "rig_distance", "rig_look_height", "rig_area")
_WORLD_FIELDS = ("world_hfov", "world_distance", "world_height", "world_pitch", "world_roll")
_RANGE_FIELDS = ("world_hfov", "world_distance", "world_height", "world_pitch", "light_elevation")
CAMERAS = ("orbit", "rig", "world")


def check(p: Params) -> None:
    if p.source not in SOURCES:
        raise ConfigError(f"dataset.source: '{p.source}' is not one of {', '.join(SOURCES)}")
    if p.full_masks not in ("render", "required"):
        raise ConfigError(f"dataset.full_masks: '{p.full_masks}' is not render or required")
    if p.source != "behave" and (p.full_masks != "render" or p.test_sequences):
        raise ConfigError("dataset.full_masks and dataset.test_sequences: read with source=behave only")
    if p.source in ("behave", "images") and not p.root:
        raise ConfigError(f"dataset.root: source={p.source} needs the "
                          + ("BEHAVE root folder" if p.source == "behave" else "folder of photos"))
    if p.image_width * 3 != p.image_height * 4:
        raise ConfigError(f"dataset.image_width/height: {p.image_width}x{p.image_height} is not 4:3")
    if p.source == "synthetic" and (min(p.n_train, p.n_val, p.n_test) < 0 or p.shapes_per_category < 1):
        raise ConfigError("dataset: synthetic frame counts must be >= 0 and shapes_per_category >= 1")
    if p.extra_shapes and not Path(p.extra_shapes).is_dir():
        raise ConfigError(f"dataset.extra_shapes: {p.extra_shapes} is not a folder (a folder of meshes or a "
                          "ShapeNetCore root)")
    if p.extra_shapes_up not in ("z", "y"):
        raise ConfigError(f"dataset.extra_shapes_up: '{p.extra_shapes_up}' is not z or y")
    if p.extra_shapes_largest_side < 0:
        raise ConfigError(f"dataset.extra_shapes_largest_side: {p.extra_shapes_largest_side} < 0")
    if p.cameras not in CAMERAS:
        raise ConfigError(f"dataset.cameras: '{p.cameras}' is not one of {', '.join(CAMERAS)}")
    if p.cameras != "orbit" and p.source != "synthetic":
        raise ConfigError(f"dataset.cameras: {p.cameras} places synthetic cameras; a BEHAVE folder has its own")
    defaults = Params()
    for name in _RIG_FIELDS:
        if p.cameras != "rig" and getattr(p, name) != getattr(defaults, name):
            raise ConfigError(f"dataset.{name}: read with cameras=rig only (cameras is {p.cameras})")
    for name in _WORLD_FIELDS:
        if p.cameras != "world" and getattr(p, name) != getattr(defaults, name):
            raise ConfigError(f"dataset.{name}: read with cameras=world only (cameras is {p.cameras})")
    for name in _RANGE_FIELDS:
        lo_hi = getattr(p, name)
        if len(lo_hi) != 2 or lo_hi[0] > lo_hi[1]:
            raise ConfigError(f"dataset.{name}: {list(lo_hi)} is not a [min, max] range")
    if not (0.0 < p.world_hfov[0] and p.world_hfov[1] < 170.0):
        raise ConfigError(f"dataset.world_hfov: {list(p.world_hfov)} must lie in (0, 170) degrees")
    if p.world_distance[0] <= 0 or p.world_height[0] < 0 or not -90 < p.world_pitch[0] <= p.world_pitch[1] < 90:
        raise ConfigError("dataset.world_*: distance must be > 0, height >= 0 (metres), pitch within (-90, 90) "
                          "degrees")
    if not 0.0 <= p.world_roll < 90.0:
        raise ConfigError(f"dataset.world_roll: {p.world_roll} is not in [0, 90) degrees")
    if not (0.0 <= p.light_elevation[0] and p.light_elevation[1] <= 90.0):
        raise ConfigError(f"dataset.light_elevation: {list(p.light_elevation)} must lie in [0, 90] degrees")
    from hoi_pipeline.data.appearance import APPEARANCES

    if p.appearance not in APPEARANCES:
        raise ConfigError(f"dataset.appearance: '{p.appearance}' is not one of {', '.join(APPEARANCES)}")
    from hoi_pipeline.data.scene import INTERACTIONS

    if p.interactions not in INTERACTIONS:
        raise ConfigError(f"dataset.interactions: '{p.interactions}' is not one of {', '.join(INTERACTIONS)}")
    for name in ("light_elevation", "background_cells", "appearance", "interactions"):
        if p.source != "synthetic" and getattr(p, name) != getattr(defaults, name):
            raise ConfigError(f"dataset.{name}: read with source=synthetic only")
    if p.rig_height <= 0 or p.rig_distance <= 0 or p.rig_area < 0 or p.rig_look_height < 0:
        raise ConfigError(f"dataset.rig_*: height {p.rig_height} and distance {p.rig_distance} must be > 0, "
                          f"area {p.rig_area} and look_height {p.rig_look_height} >= 0 (metres)")


def params_unused(p: Params) -> tuple[str, ...]:
    """Only a BEHAVE root has bodies to register: the synthetic and photo datasets keep their keys
    whatever registration_steps is."""
    return () if p.source == "behave" else ("registration_steps",)


def run(ctx, p: Params) -> dict:
    from hoi_pipeline.data.schema import SPLITS

    check(p)
    size = (p.image_width, p.image_height)
    counts = {"train": p.n_train, "val": p.n_val, "test": p.n_test}
    if p.source == "behave":
        source = _BehaveSource(Path(p.root), size, counts, p)
    elif p.source == "images":
        source = _PhotoSource(Path(p.root), size, counts["test"])
    else:
        source = _SyntheticSource(p, size, counts)
    extra, extra_record = [], None
    if p.extra_shapes:  # first: a corpus that cannot be used fails before the synthetic shapes are built
        extra, extra_record = _extra_shapes(ctx, p)
    shapes = source.shapes(ctx) + extra
    _write_shapes(ctx, shapes)
    ctx.array("body/faces", source.body_faces.shape, "int32")[:] = source.body_faces

    summary = {"source": p.source, "shapes": len(shapes), "splits": {}}
    if p.source == "synthetic":
        summary["cameras"] = p.cameras
    if p.source == "images":
        summary["intrinsics"] = source.intrinsics_sources
    if extra_record is not None:
        summary["extra_shapes"] = extra_record
    for split in SPLITS:
        items = source.frames(ctx, split, shapes)
        writer = _FrameWriter(ctx, split, len(items))
        ctx.map(source.read, items, chunk_size=p.chunk_size, write=writer, desc=f"{split} frames")
        writer.finish(source.sizes, source.absent)
        summary["splits"][split] = _split_summary(ctx.output()[split], p.source == "synthetic")
    if p.source == "behave":
        summary["registration"] = source.registration_summary()
    if p.source == "behave" and source.native_visibility:
        summary["skipped_no_full_mask"] = source.skipped  # CHORE's protocol: frames without k1.obj_rend_full
    return summary


PLAUSIBLE_SIDE_M = (0.01, 10.0)  # largest sides outside this are not objects a person handles, in metres


def _extra_shapes(ctx, p: Params) -> tuple[list[dict], dict]:
    """The extra corpus's shapes, and the record for the summary: {"read": n, "skipped":
    [messages], "implausible_size": [...], "note": ...} (each skipped file, implausible size and
    note also logged). A corpus with no usable mesh is an error, not zero extra shapes."""
    import warnings

    from hoi_pipeline.data.shape_corpus import MESH_SUFFIXES, SkippedShapeWarning, shapenet_layout
    from hoi_pipeline.data.synthetic import corpus_shapes

    root = Path(p.extra_shapes)
    record: dict = {}
    if shapenet_layout(root) == "v1":
        record["note"] = (f"{root} looks like ShapeNetCore v1 (<synset>/<model>/model.obj): read as a mesh folder, "
                          "in the files' units and with dataset.extra_shapes_up; v2's layout is read with its "
                          "Y-up orientation and scaled to metric sizes per category")
        ctx.log(record["note"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SkippedShapeWarning)
        shapes = corpus_shapes(root, p.extra_shapes_up, p.extra_shapes_largest_side or None)
    skipped = []
    for w in caught:
        if issubclass(w.category, SkippedShapeWarning):
            skipped.append(str(w.message))
            ctx.log(str(w.message))
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)  # not ours: pass it on
    if not shapes:
        found = sorted({f.suffix.lower() for f in root.rglob("*") if f.is_file()} - set(MESH_SUFFIXES))
        raise MissingInputError(f"dataset.extra_shapes: {root} holds no usable mesh"
                                + (f" ({len(skipped)} file(s) skipped, e.g. {skipped[0]})" if skipped else "")
                                + f"; mesh files are read with the suffixes {', '.join(MESH_SUFFIXES)}"
                                + (f" (found others: {', '.join(found)})" if found else ""))
    low, high = PLAUSIBLE_SIDE_M
    implausible = []
    for s in shapes:
        side = float((s["vertices"].max(0) - s["vertices"].min(0)).max())
        if not low <= side <= high:
            implausible.append(f"{s['shape_id']}: largest side {side:.3g} m")
    if implausible:
        ctx.log(f"dataset.extra_shapes: {len(implausible)} shape(s) with a largest side outside {low}-{high} m, "
                f"e.g. {implausible[0]} (millimetres? set dataset.extra_shapes_largest_side, or rescale the files)")
    return shapes, {"read": len(shapes), "skipped": skipped, "implausible_size": implausible, **record}


class _SyntheticSource:
    def __init__(self, p: Params, size, counts):
        from hoi_pipeline.data import synthetic

        self.p, self.size, self.counts, self.lib = p, size, counts, synthetic
        self.read = synthetic.generate_frame
        self.sizes = synthetic.frame_sizes(size)
        self.body_faces = synthetic.body_faces()
        self.absent = frozenset()

    def shapes(self, ctx) -> list[dict]:
        specs = self.lib.plan_shapes(self.p.seed, self.p.shapes_per_category)
        return ctx.map(self.lib.build_shape, specs, chunk_size=20, desc="shapes")

    def frames(self, ctx, split: str, shapes: list[dict]) -> list:
        rig = None
        if self.p.cameras == "rig":
            from hoi_pipeline.data.viewpoints import CameraRig

            rig = CameraRig(self.p.rig_height, self.p.rig_distance, self.p.rig_look_height, self.p.rig_area)
        world = None
        if self.p.cameras == "world":
            from hoi_pipeline.data.viewpoints import WorldCameras

            world = WorldCameras(hfov=self.p.world_hfov, distance=self.p.world_distance, height=self.p.world_height,
                                 pitch=self.p.world_pitch, roll=self.p.world_roll)
        return self.lib.plan_frames(self.p.seed, split, self.counts[split], shapes, self.size, self.p.max_tries, rig,
                                    world, self.p.light_elevation, self.p.background_cells, self.p.appearance,
                                    self.p.interactions)


class _BehaveSource:
    """BEHAVE frames of camera k1; the shapes table holds the templates of the objects seen."""

    def __init__(self, root: Path, size, counts, p: Params):
        from hoi_pipeline.data import behave

        self.root, self.size, self.counts, self.lib = root, size, counts, behave
        self.native_visibility = p.full_masks == "required"
        tests = behave.read_test_sequences(p.test_sequences) if p.test_sequences else None
        self.refs, self.skipped = {}, {}
        for split, n in counts.items():
            refs = behave.list_frames(root, split, tests)
            if self.native_visibility:  # CHORE's protocol: a frame without its full mask is skipped, counted
                kept = [r for r in refs if behave.has_full_mask(root, r)]
                self.skipped[split] = len(refs) - len(kept)
                refs = kept
            if p.min_visibility > 0:
                refs = behave.filter_visible(root, refs, p.min_visibility, size)
            self.refs[split] = refs if n < 0 else refs[:n]
        # Before the first frame is read: the root's content is in the stage's key, so a file
        # restored after a run stopped at its frame would start the stage over.
        missing = behave.missing_frame_files(root, [r for refs in self.refs.values() for r in refs])
        if missing:
            shown = ", ".join(str(path) for path in missing[:3]) + (", ..." if len(missing) > 3 else "")
            raise MissingInputError(f"dataset.root: {len(missing)} file(s) that the selected BEHAVE frames need are "
                                    f"missing or empty: {shown} (checked before any frame is stored)")
        self.objects = sorted({r.object_name for refs in self.refs.values() for r in refs})
        first = next((refs[0] for refs in self.refs.values() if refs), None)
        if first is None:
            raise ConfigError(f"dataset.root: no BEHAVE frames found under {root}")
        from hoi_pipeline.data.synthetic import body_faces
        from hoi_pipeline.human.anny_body import MAIN_BONES

        self.steps = p.registration_steps
        self.body_faces = body_faces()  # the bodies stored are the registered Anny bodies
        self.sizes = {"W": size[0], "H": size[1], "V": int(self.body_faces.max()) + 1, "J": len(MAIN_BONES)}
        self.read = behave.read_frame_for_store
        self.absent = behave.REGISTERED_ABSENT - {"shape_index"}  # read_frame_for_store adds it
        self.registered: dict[str, list[dict]] = {}

    def shapes(self, ctx) -> list[dict]:
        from hoi_pipeline.data.categories import category_id
        from hoi_pipeline.data.schema import SPLIT_IDS

        out = []
        for name in self.objects:
            t = self.lib.read_template(self.root, name)
            out.append({"vertices": t.vertices, "faces": t.faces, "category": category_id(name),
                        "split": SPLIT_IDS["train"], "shape_id": f"behave/{name}", "contacts": {}})
        return out

    def frames(self, ctx, split: str, shapes: list[dict]) -> list:
        """The split's frame items, each with its body registration: registered here first, in blocks
        of consecutive frames of a sequence (one task each, kept across an interrupted run)."""
        index = {s["shape_id"]: i for i, s in enumerate(shapes)}
        refs = self.refs[split]
        blocks = [(str(self.root), block, self.steps) for block in self.lib.registration_blocks(refs)]
        per_block = ctx.map(self.lib.register_block, blocks, chunk_size=1,
                            desc=f"{split} body registration") if blocks else []
        registered = [params for block in per_block for params in block]
        self.registered[split] = registered
        return [(str(self.root), ref, self.size, index[f"behave/{ref.object_name}"], self.native_visibility, reg)
                for ref, reg in zip(refs, registered)]

    def registration_summary(self) -> dict:
        """The dataset summary's "registration": the Anny registration of the GT bodies, per split
        and over all: frames, residual_cm_mean / _max (mean distance between the registered and the
        GT body surfaces, cm), warm_started (frames started from the previous frame's fit),
        seconds_per_frame (wall), and the steps."""
        import numpy as np

        def stats(regs: list[dict]) -> dict:
            if not regs:
                return {"frames": 0}
            residual = np.array([r["residual_cm"] for r in regs])
            return {"frames": len(regs), "residual_cm_mean": round(float(residual.mean()), 3),
                    "residual_cm_max": round(float(residual.max()), 3),
                    "warm_started": int(sum(bool(r["warm"]) for r in regs)),
                    "seconds_per_frame": round(float(np.mean([r["seconds"] for r in regs])), 3)}

        out = stats([r for regs in self.registered.values() for r in regs])
        out["steps"] = self.steps
        out["splits"] = {split: stats(regs) for split, regs in self.registered.items()}
        return out


class _PhotoSource:
    """The user's photos as the test split (data/photos.py); no shapes, no bodies, no GT."""

    def __init__(self, root: Path, size, n_test: int):
        import collections

        import numpy as np
        from PIL import Image

        from hoi_pipeline.data import photos

        paths = photos.list_photos(root)
        self.paths = paths if n_test < 0 else paths[:n_test]
        self.size = size
        self.read = photos.read_photo_item
        self.sizes = {"W": size[0], "H": size[1]}
        self.absent = photos.ABSENT
        self.body_faces = np.zeros((0, 3), np.int32)
        sources = collections.Counter()
        for path in self.paths:
            with Image.open(path) as image:  # the size as stored; the source does not depend on it
                sources[photos.photo_intrinsics(path, image.size).source] += 1
        self.intrinsics_sources = dict(sorted(sources.items()))

    def shapes(self, ctx) -> list[dict]:
        return []

    def frames(self, ctx, split: str, shapes: list[dict]) -> list:
        return [(str(path), self.size) for path in self.paths] if split == "test" else []


def _write_shapes(ctx, shapes: list[dict]) -> None:
    import numpy as np

    voff = np.cumsum([0] + [len(s["vertices"]) for s in shapes]).astype(np.int64)
    foff = np.cumsum([0] + [len(s["faces"]) for s in shapes]).astype(np.int64)
    n = len(shapes)
    ctx.array("shapes/vertices", (voff[-1], 3), "float32", attrs={"units": "m", "frame": "object canonical"})[:] = \
        np.concatenate([s["vertices"] for s in shapes]) if shapes else np.zeros((0, 3))
    ctx.array("shapes/faces", (foff[-1], 3), "int32")[:] = \
        np.concatenate([s["faces"] for s in shapes]) if shapes else np.zeros((0, 3))
    ctx.array("shapes/vertex_offsets", (n + 1,), "int64")[:] = voff
    ctx.array("shapes/face_offsets", (n + 1,), "int64")[:] = foff
    ctx.array("shapes/category", (n,), "int16", attrs={"doc": "category id; -1 for extra shapes of other labels"})[:] = \
        [s["category"] for s in shapes]
    ctx.array("shapes/split", (n,), "int8", attrs={"doc": "0 train, 1 val, 2 test, 3 extra corpus"})[:] = \
        [s["split"] for s in shapes]
    ctx.array("shapes/shape_id", (n,), str)[:] = np.array([s["shape_id"] for s in shapes])


class _FrameWriter:
    """Writes each finished chunk of frame dicts into <split>/<field> arrays, created from the
    first chunk's values (their shapes depend on the image size and the body topology)."""

    def __init__(self, ctx, split: str, n: int):
        self.ctx, self.split, self.n = ctx, split, n

    def _array(self, name: str, shape: tuple, dtype):
        from hoi_pipeline.data.schema import FIELDS_BY_NAME

        f = FIELDS_BY_NAME.get(name)
        attrs = {"units": f.units, "frame": f.frame, "doc": f.doc} if f else {}
        return self.ctx.array(f"{self.split}/{name}", (self.n,) + tuple(shape), f.dtype if f else dtype,
                              chunks=(FRAME_CHUNK,) + tuple(shape), attrs=attrs)

    def __call__(self, start: int, frames: list[dict]) -> None:
        import numpy as np

        for name in frames[0]:
            values = np.stack([np.asarray(f[name]) for f in frames])
            self._array(name, values.shape[1:], values.dtype)[start:start + len(frames)] = values

    def finish(self, sizes: dict, absent: frozenset) -> None:
        """A split without frames still gets (0, ...) arrays, so that every split has one schema."""
        if self.n:
            return
        from hoi_pipeline.data.schema import FRAME_FIELDS, resolve_shape

        for f in FRAME_FIELDS:
            if f.name not in absent:
                self._array(f.name, resolve_shape(f, sizes), f.dtype)
        self._array("attempts", (), "int16")


def _split_summary(group, cameras: bool = False) -> dict:
    """A split's frames, categories, visibility, rejected compositions and, with ``cameras``
    (synthetic frames, whose world is the floor's), min / median / max of each camera measure of
    viewpoints.camera_stats."""
    import numpy as np

    if "visibility" not in group or group["visibility"].shape[0] == 0:
        return {"frames": 0}
    vis = np.asarray(group["visibility"][:])
    out = {
        "frames": int(vis.shape[0]),
        "categories": int(len(np.unique(np.asarray(group["category"][:])))),
        "visibility_mean": float(vis.mean()),
        "low_visibility_share": float((vis < 0.3).mean()),
    }
    if "attempts" in group:
        out["rejected_share"] = float(1.0 - vis.shape[0] / np.asarray(group["attempts"][:]).sum())
    if cameras:
        from hoi_pipeline.data.viewpoints import camera_stats

        size = (group["image"].shape[2], group["image"].shape[1])
        stats = camera_stats(group["K"][:], group["R_cw"][:], group["t_cw"][:], group["human_root_t"][:], size)
        out["cameras"] = {name: [round(float(q), 3) for q in np.quantile(v, (0.0, 0.5, 1.0))]
                          for name, v in stats.items()}  # min, median, max
    return out


def inspect_png(folder: Path, sample: int, png: Path, p: Params, split: str | None = None) -> None:
    """The image with masks and both projected 3D boxes, beside a top view (paper Fig. 3)."""
    import numpy as np
    import zarr

    from hoi_pipeline.viz import drawing
    from hoi_pipeline.data.categories import CATEGORY_NAMES
    from hoi_pipeline.data.schema import SPLITS
    from hoi_pipeline.geometry.boxes import box_corners

    split = split or "test"
    root = zarr.open_group(str(folder / "data.zarr"), mode="r")
    if split not in SPLITS or split not in root:  # its other groups (shapes, body) are no splits
        raise ConfigError(f"--split {split}: not a split of the dataset; valid: "
                          f"{', '.join(s for s in SPLITS if s in root)}")
    g = root[split]
    n = g["image"].shape[0]
    if not 0 <= sample < n:
        raise ConfigError(f"--sample {sample}: split '{split}' has {n} frames")
    image = np.asarray(g["image"][sample])
    K = np.asarray(g["K"][sample], np.float64)
    pic = drawing.overlay_mask(image, np.asarray(g["human_mask"][sample]), drawing.BLUE, 0.35)
    pic = drawing.overlay_mask(pic, np.asarray(g["object_mask"][sample]), drawing.RED, 0.35)
    boxes = []
    for who, colour in (("human", drawing.BLUE), ("object", drawing.RED)):
        corners = box_corners(*(np.asarray(g[f"{who}_box_{k}"][sample], np.float64) for k in ("center", "dims", "R")))
        pic = drawing.draw_box(pic, corners, K, colour)
        boxes.append((corners, colour))
    points = [(np.asarray(g["human_vertices"][sample], np.float64)[::20], drawing.BLUE)]
    title = f"{CATEGORY_NAMES[int(g['category'][sample])]}  vis {float(g['visibility'][sample]):.2f}"
    top = drawing.top_view(boxes, points, size=image.shape[0])
    drawing.save_png(png, drawing.side_by_side([drawing.label(pic, title), top]))
