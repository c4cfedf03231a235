"""Readers for shape corpora: extra training shapes for the shape prior.

    iter_mesh_folder(root, up="z", largest_side=None) -> Iterator[CorpusShape]
    iter_shapenet(root, synsets=None, largest_side=SHAPENET_LARGEST_SIDE) -> Iterator[CorpusShape]
    shapenet_layout(root) -> "v2" | "v1" | None

Each yields CorpusShape(shape_id, label, mesh), in sorted order of shape_id. The mesh is put in
the canonical object frame of the procedural objects (docs/CONVENTIONS.md): Z up, front -Y,
centred on its axis-aligned bounding-box centre. Scenes with several geometries are
concatenated, their transforms applied. Meshes are not repaired: a corpus mesh need not be
watertight.

Scale: a mesh folder keeps the file's units by default (largest_side=None), which suits
metric scans such as BEHAVE's templates. ShapeNet models are normalised to a unit diagonal,
not metric, so by default each is scaled so that its largest AABB side has the typical real
size of its category (SHAPENET_LARGEST_SIDE, estimates in metres; FALLBACK_LARGEST_SIDE for
synsets not listed). Pass a float to scale every shape to that largest side instead.

A file that cannot be read, or holds no triangles, or has non-finite or zero-size geometry,
is skipped with a SkippedShapeWarning naming the file and the problem; the rest is read.
Finite means finite in float32, the dtype the dataset stores the normalised coordinates in.

This module imports trimesh: import it lazily (inside functions) from anything the CLI loads.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Literal, NamedTuple

import numpy as np
import trimesh

MESH_SUFFIXES = (".obj", ".ply", ".off", ".stl", ".glb", ".gltf")

# ShapeNetCore v2 models: +Y up, front -Z. This proper rotation takes +Y to +Z and -Z to -Y.
Y_UP_FRONT_MINUS_Z_TO_CANONICAL = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])

# The ShapeNetCore synsets closest to the BEHAVE objects: label and typical largest side (m).
_SHAPENET_SYNSETS = {
    "02747177": ("trashcan", 0.6),
    "02773838": ("bag", 0.45),
    "02801938": ("basket", 0.45),
    "02828884": ("bench", 1.4),
    "02933112": ("cabinet", 1.0),
    "03001627": ("chair", 0.9),
    "03085013": ("keyboard", 0.45),
    "03211117": ("display", 0.55),
    "03642806": ("laptop", 0.35),
    "04256520": ("sofa", 1.9),
    "04379243": ("table", 1.2),
}
SHAPENET_LABELS: dict[str, str] = {synset: label for synset, (label, _) in _SHAPENET_SYNSETS.items()}
SHAPENET_LARGEST_SIDE: dict[str, float] = {label: size for label, size in _SHAPENET_SYNSETS.values()}
FALLBACK_LARGEST_SIDE = 1.0

_SHAPENET_MODEL_FILE = Path("models") / "model_normalized.obj"


class CorpusShape(NamedTuple):
    shape_id: str  # path relative to the corpus root (posix), stable across runs and machines
    label: str  # category label
    mesh: trimesh.Trimesh


class SkippedShapeWarning(UserWarning):
    """A corpus file was skipped; the message names the file and the problem."""


class UnusableMeshError(ValueError):
    """A mesh file was read but holds no usable triangle geometry."""


def normalise(
    mesh: trimesh.Trimesh, up: Literal["z", "y"] = "z", largest_side: float | None = None
) -> trimesh.Trimesh:
    """The mesh in the canonical frame: rotated to Z up if `up` is "y" (front -Z assumed, as
    in ShapeNetCore v2), centred on its AABB centre, scaled so its largest AABB side is
    `largest_side` metres unless that is None. Modifies and returns `mesh`."""
    if up == "y":
        rotation = np.eye(4)
        rotation[:3, :3] = Y_UP_FRONT_MINUS_Z_TO_CANONICAL
        mesh.apply_transform(rotation)
    elif up != "z":
        raise ValueError(f"up must be 'z' or 'y', not {up!r}")
    mesh.apply_translation(-mesh.bounds.mean(axis=0))
    if largest_side is not None:
        mesh.apply_scale(largest_side / float(mesh.extents.max()))
    return mesh


def load_mesh(path: Path) -> trimesh.Trimesh:
    """One triangle mesh from a mesh file (scenes concatenated), as stored in the file.

    Raises UnusableMeshError naming the file when it holds no usable triangle geometry, and
    whatever the format's parser raises when the file is broken.
    """
    # Materials and textures are not needed for shape and are often missing in corpora. Loaded
    # unprocessed: trimesh's processing drops non-finite vertices with their faces, which would
    # let a corrupt file through as a mesh with holes; it runs after the check.
    loaded = trimesh.load(path, skip_materials=True, process=False)
    if isinstance(loaded, trimesh.Scene):
        meshes = [g for g in loaded.geometry.values() if isinstance(g, trimesh.Trimesh)]
        if not meshes:
            raise UnusableMeshError(f"{path}: no triangle geometry")
        if not all(np.isfinite(g.vertices).all() for g in meshes):
            raise UnusableMeshError(f"{path}: non-finite vertex coordinates")
        loaded = loaded.to_mesh()
    if not isinstance(loaded, trimesh.Trimesh) or len(loaded.faces) == 0:
        raise UnusableMeshError(f"{path}: no triangles")
    if not np.isfinite(loaded.vertices).all():
        raise UnusableMeshError(f"{path}: non-finite vertex coordinates")
    loaded.process()  # merge duplicate vertices, what trimesh.load did before (degenerate faces stay: sdf checks area)
    if len(loaded.faces) == 0:
        raise UnusableMeshError(f"{path}: no triangles")
    if float(loaded.extents.max()) <= 0.0:
        raise UnusableMeshError(f"{path}: all vertices coincide")
    return loaded


def _read(path: Path, up: Literal["z", "y"], largest_side: float | None) -> trimesh.Trimesh | None:
    """load_mesh then normalise, or None after a SkippedShapeWarning when the file cannot be used."""
    try:
        mesh = load_mesh(path)
    except UnusableMeshError as error:
        problem = str(error)
    # Broken files raise whatever their format's parser trips on (ValueError, IndexError,
    # struct.error, UnicodeDecodeError, ...); any of them means: skip this file, read the rest.
    except Exception as error:  # noqa: BLE001
        problem = f"{path}: cannot read: {type(error).__name__}: {error}"
    else:
        mesh = normalise(mesh, up, largest_side)
        # The dataset stores the coordinates as float32 (data/synthetic.py): a finite float64
        # beyond its range would be stored as +-inf.
        with np.errstate(over="ignore"):  # the overflow is what is checked, and reported below
            fits = np.isfinite(mesh.vertices.astype(np.float32)).all()
        if fits:
            return mesh
        problem = (f"{path}: non-finite vertex coordinates as float32 (up to {np.abs(mesh.vertices).max():.3g} "
                   "after normalising, beyond its range)")
    warnings.warn(f"skipping corpus file {problem}", SkippedShapeWarning)
    return None


def shapenet_layout(root: str | Path) -> str | None:
    """"v2" for ShapeNetCore v2's <synset>/<model>/models/model_normalized.obj, "v1" for v1's
    <synset>/<model>/model.obj, None for anything else (a plain mesh folder)."""
    root = Path(root)
    if any(root.glob(f"*/*/{_SHAPENET_MODEL_FILE.as_posix()}")):
        return "v2"
    return "v1" if any(root.glob("*/*/model.obj")) else None


def iter_mesh_folder(
    root: str | Path, up: Literal["z", "y"] = "z", largest_side: float | None = None
) -> Iterator[CorpusShape]:
    """Every mesh file (MESH_SUFFIXES, any case) under `root`, recursively.

    shape_id: the file's path relative to root; label: the name of the first folder below
    root that holds it (root's own name for files directly in root).
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"mesh folder {root} does not exist or is not a folder")
    files = sorted(
        (p.relative_to(root) for p in root.rglob("*") if p.is_file() and p.suffix.lower() in MESH_SUFFIXES),
        key=lambda rel: rel.as_posix(),
    )
    for rel in files:
        mesh = _read(root / rel, up, largest_side)
        if mesh is not None:
            label = rel.parts[0] if len(rel.parts) > 1 else root.name
            yield CorpusShape(rel.as_posix(), label, mesh)


def iter_shapenet(
    root: str | Path,
    synsets: Sequence[str] | None = None,
    largest_side: float | Mapping[str, float] | None = SHAPENET_LARGEST_SIDE,
) -> Iterator[CorpusShape]:
    """ShapeNetCore v2 models under `root`: <synset>/<model>/models/model_normalized.obj.

    synsets: the synset ids to read (default: every folder under root). shape_id:
    "<synset>/<model>"; label: SHAPENET_LABELS[synset], or the synset id when not listed.
    largest_side: metres per label (a mapping; FALLBACK_LARGEST_SIDE for labels not in it),
    one size for all (a float), or None to keep ShapeNet's unit-diagonal scale.
    A model folder without its model file is skipped with a SkippedShapeWarning.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"ShapeNet root {root} does not exist or is not a folder")
    if synsets is None:
        synset_dirs = sorted(p for p in root.iterdir() if p.is_dir())
    else:
        synset_dirs = [root / s for s in sorted(synsets)]
        missing = [str(p) for p in synset_dirs if not p.is_dir()]
        if missing:
            raise FileNotFoundError(f"ShapeNet synset folders not found: {', '.join(missing)}")
    for synset_dir in synset_dirs:
        label = SHAPENET_LABELS.get(synset_dir.name, synset_dir.name)
        if isinstance(largest_side, Mapping):
            size = largest_side.get(label, FALLBACK_LARGEST_SIDE)
        else:
            size = largest_side
        for model_dir in sorted(p for p in synset_dir.iterdir() if p.is_dir()):
            path = model_dir / _SHAPENET_MODEL_FILE
            if not path.is_file():
                warnings.warn(f"skipping corpus file {path}: missing", SkippedShapeWarning)
                continue
            mesh = _read(path, "y", size)
            if mesh is not None:
                yield CorpusShape(f"{synset_dir.name}/{model_dir.name}", label, mesh)
