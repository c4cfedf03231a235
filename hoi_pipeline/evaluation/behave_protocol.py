"""Scoring as the HOI literature does it (BEHAVE / CHORE protocol), and its summary tables.

Per frame: one similarity Procrustes (scale, rotation, translation) takes the reconstructed body
onto the GT body (same mesh topology, vertex to vertex); the same transform is applied to the
reconstructed object. A BEHAVE-read dataset's GT bodies are Anny registrations of the GT body
meshes (data/behave.py), so the Procrustes is vertex to vertex there too ("registered"). Bodies of
different topologies (an Anny reconstruction against a body mesh of another topology) have no
vertex correspondence: their similarity comes from ICP between samples of the two surfaces
instead (:data:`ALIGNMENTS`). Each mesh is then sampled with N area-uniform surface points and the
Chamfer distance is the mean nearest-neighbour distance pred -> GT plus GT -> pred (L2, not
squared, summed), reported in cm; F-score at a threshold (5 cm) alongside (evaluation/chamfer.py).

Arrays in, numbers out. Meshes are (vertices (V, 3) float metres, faces (F, 3) int) in one frame
(the camera frame). The summaries and tables over frames are evaluation/summary.py and
evaluation/report.py.
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.evaluation.chamfer import chamfer_cm_and_fscore, normalised_scale
from hoi_pipeline.geometry.procrustes import Similarity, apply_similarity, similarity_icp, similarity_procrustes
from hoi_pipeline.geometry.surface_sampling import nearest_tree, sample_surface

SAMPLES = 10_000
FSCORE_THRESHOLD_M = 0.05


ALIGNMENTS = {
    "vertex": "similarity Procrustes, vertex to vertex (BEHAVE protocol)",
    "registered": "similarity Procrustes, vertex to vertex (BEHAVE protocol), onto the GT body's Anny registration "
                  "(each GT body mesh registered to Anny by the dataset stage; its residual in the dataset summary)",
    "icp": "similarity ICP between area-uniform samples of the two body surfaces (the bodies differ in "
           "topology, so the protocol's vertex Procrustes does not apply)",
}


def alignment_kind(pred_body: np.ndarray, gt_body: np.ndarray) -> str:
    """The key of :data:`ALIGNMENTS` that :func:`body_alignment` uses for these two bodies."""
    return "vertex" if np.shape(pred_body) == np.shape(gt_body) else "icp"


def score_alignment(pred_bodies, gt_split) -> str:
    """The key of :data:`ALIGNMENTS` that score's summary names for a split: :func:`alignment_kind`
    of the first bodies, "registered" where it is "vertex" and the split's GT bodies are Anny
    registrations (they carry data.behave.REGISTRATION_RESIDUAL).

    Args:
        pred_bodies: (N, V, 3) array-like, the reconstructed bodies (human's vertices).
        gt_split: the dataset's split group (human_vertices (N, V', 3)).
    """
    from hoi_pipeline.data.behave import REGISTRATION_RESIDUAL

    kind = alignment_kind(pred_bodies[:1], gt_split["human_vertices"][:1])
    return "registered" if kind == "vertex" and REGISTRATION_RESIDUAL in gt_split else kind


PROFILE_FOR_PROTOCOL = {"behave": "behave", "chore": "chore"}
"""The profile that scores a BEHAVE root under each score.protocol (pipeline.yaml)."""


def upstream_params(folders: dict) -> dict[str, dict]:
    """Every upstream artifact's params by pipeline stage, walking the manifests from ``folders``
    ({input name: artifact folder}) through each manifest's inputs (engine.store.upstream_dir)."""
    import json
    from pathlib import Path

    from hoi_pipeline.engine.store import MANIFEST, upstream_dir

    out: dict[str, dict] = {}
    todo = [Path(f) for f in folders.values()]
    while todo:
        folder = todo.pop()
        m = json.loads((folder / MANIFEST).read_text())
        if m["stage"] in out:
            continue
        out[m["stage"]] = m["params"]
        todo += [upstream_dir(folder, name) for name in m.get("inputs", {})]
    return out


def other_box_mode_command(folders: dict, score_params: dict, box_mode: str, pipeline_path=None) -> str | None:
    """The `hoi run score` command that scores the other box mode of a BEHAVE root with the
    configuration this one was made with: the profile of score.protocol (PROFILE_FOR_PROTOCOL),
    a ``--set stage.name=value`` for every hashed param of score and of its upstream artifacts
    whose value differs from that profile's (dataset.root first), then ``--set decode.box_mode``;
    checked to resolve back to those values. None for a dataset that is not a BEHAVE root, or where
    the profile is not in the pipeline or the values cannot be written as sets.

    Args:
        folders: {input name: artifact folder} of score's inputs (their manifests are walked).
        score_params: score's params (dataclasses.asdict). box_mode: "gt" | "predicted", this run's.
        pipeline_path: pipeline.yaml (default: the repository's).
    """
    import dataclasses
    import json
    import shlex
    from pathlib import Path

    from hoi_pipeline.engine.config import load_pipeline, resolve_params
    from hoi_pipeline.engine.errors import ConfigError

    made = {**upstream_params(folders), "score": score_params}
    if made.get("dataset", {}).get("source") != "behave":
        return None
    path = Path(pipeline_path) if pipeline_path else Path(__file__).resolve().parents[2] / "pipeline.yaml"
    profile = PROFILE_FOR_PROTOCOL.get(score_params.get("protocol", "behave"))
    norm = lambda v: json.loads(json.dumps(v))  # noqa: E731  (tuples -> lists, as a manifest holds them)

    def differing(resolved) -> list[tuple[str, str, object]]:
        out = []
        for stage in sorted(made, key=lambda st: (st != "dataset", st)):
            if stage not in resolved:
                continue
            names = [f.name for f in dataclasses.fields(resolved[stage]) if f.metadata.get("hashed", True)]
            for name in sorted(names, key=lambda n: n != "root"):
                if (stage, name) != ("decode", "box_mode") and name in made[stage] \
                        and norm(made[stage][name]) != norm(getattr(resolved[stage], name)):
                    out.append((stage, name, made[stage][name]))
        return out

    other = "predicted" if box_mode == "gt" else "gt"
    try:
        pipe = load_pipeline(path)
        sets = [f"{st}.{n}={v if isinstance(v, str) else json.dumps(v)}" for st, n, v in differing(
            resolve_params(pipe, profile=profile))] + [f"decode.box_mode={other}"]
        if profile is None or differing(resolve_params(pipe, profile=profile, sets=sets)):
            return None
    except (ConfigError, OSError):
        return None
    return " ".join(["hoi", "run", "score", "--profile", profile] + [w for x in sets for w in ("--set", shlex.quote(x))])


ICP_SAMPLES = 5000  # area-uniform surface points per body for ICP


def body_alignment(pred_body: np.ndarray, gt_body: np.ndarray, pred_faces=None, gt_faces=None) -> Similarity:
    """Similarity taking the reconstructed body's (V, 3) vertices onto the GT body's (V', 3):
    Procrustes when V == V' (one topology), else :func:`similarity_icp`. With both bodies' faces
    ICP runs on ICP_SAMPLES area-uniform surface points of each (seeded: the same every time), so
    that where one mesh has denser vertices (an Anny face, an SMPL hand) does not pull the fit
    toward it; without faces, on the vertices."""
    pred_body, gt_body = np.asarray(pred_body, np.float64), np.asarray(gt_body, np.float64)
    if alignment_kind(pred_body, gt_body) == "vertex":
        return similarity_procrustes(pred_body, gt_body)
    if pred_faces is None or gt_faces is None:
        return similarity_icp(pred_body, gt_body)
    rng = np.random.default_rng(0)
    return similarity_icp(sample_surface(pred_body, pred_faces, ICP_SAMPLES, rng),
                          sample_surface(gt_body, gt_faces, ICP_SAMPLES, rng))


def mesh_distance(pred: tuple, gt: tuple, rng: np.random.Generator, transform: Similarity | None = None,
                  n: int = SAMPLES, threshold: float = FSCORE_THRESHOLD_M) -> dict:
    """Chamfer (cm) and F-score at ``threshold`` (m) between two meshes, after applying
    ``transform`` to the prediction; ``n`` area-uniform samples per mesh."""
    p = sample_surface(*pred, n, rng)
    g = sample_surface(*gt, n, rng)
    if transform is not None:
        p = apply_similarity(p, transform)
    return chamfer_cm_and_fscore(p, g, threshold)


class GTSurface:
    """Distances of reconstructions to one GT mesh by the protocol of :func:`mesh_distance` (the
    same numbers, bit for bit: tested), sharing the GT samples and their KD-tree between the
    methods of a frame instead of rebuilding them for every Chamfer and F-score.

    mesh_distance draws the prediction's samples from the generator, then the GT's. Every call
    here starts a fresh generator from ``seed``; the prediction's draws consume a fixed number of
    values whatever its mesh, so the GT samples are the same for every method and are drawn once.

    Args:
        vertices (V, 3) float, faces (F, 3) int: the GT mesh, metres.
        seed: seeds numpy's default_rng (an int or a sequence of ints).
        n: area-uniform samples per mesh; threshold: the F-score's distance, metres.
    """

    def __init__(self, vertices, faces, seed, n: int, threshold: float):
        self.mesh, self.seed, self.n, self.threshold = (vertices, faces), seed, int(n), float(threshold)
        self.points = self.tree = self.scale = None

    def distance(self, pred: tuple, transform: Similarity | None = None) -> dict:
        """{"chamfer_cm", "fscore", the normalised F-scores} of a (vertices, faces) prediction,
        ``transform`` applied to it (chamfer.chamfer_cm_and_fscore)."""
        rng = np.random.default_rng(self.seed)
        p = sample_surface(*pred, self.n, rng)
        if self.points is None:
            self.points = sample_surface(*self.mesh, self.n, rng)
            self.tree = nearest_tree(self.points)
            self.scale = normalised_scale(self.points)
        if transform is not None:
            p = apply_similarity(p, transform)
        return chamfer_cm_and_fscore(p, self.points, self.threshold, self.tree, self.scale)


def box_mesh(centre: np.ndarray, dims: np.ndarray, rotation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A box as a closed triangle mesh in the outer frame (the 'box' baseline)."""
    from hoi_pipeline.geometry.boxes import CORNER_SIGNS

    vertices = centre + (CORNER_SIGNS * np.asarray(dims) / 2.0) @ np.asarray(rotation).T
    # two triangles per face, outward winding for the corner order of geometry/boxes.py
    faces = np.array([[0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
                      [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7]])
    return vertices, faces
