"""The shape prior as a library: SDF grids of meshes, the PVQ-VAE's training loop, encoding,
decoding and reconstruction metrics. Knows nothing of the artifact store (stages/ does).

Normalised frame. A shape is normalised into the unit cube of its axis-aligned bounding box:
``p_n = (p - centre) / scale`` with ``centre`` the AABB centre and ``scale`` its largest side
(metres per normalised unit), so the shape touches [-0.5, 0.5]^3 on its longest axis. The SDF
grid is the cube of side ``padding`` (normalised units) centred on the origin: in metric terms the
object box's grid of docs/CONVENTIONS.md (side = largest box side x padding), which is why the
later stages can place a decoded grid in any predicted 3D box knowing only its dims.

Grid values: signed distance in normalised units at the voxel centres (negative inside),
clamped to [-tau, tau]; index [i, j, k] <-> (x_i, y_j, z_k) (hoi_pipeline.geometry.sdf.Grid).
Multiply by ``scale`` for metres.

Metrics (on a grid reconstructed by the PVQ-VAE):
- IoU of occupancy (sdf <= 0) between reconstructed and ground-truth grids at the grid's own
  resolution (AutoSDF's metric).
- Chamfer at real scale, centimetres: mean distance from the reconstructed surface to the true
  mesh plus mean distance from the true mesh to the reconstructed surface. Each mean is over
  area-uniform samples of one surface and the *exact* point-to-mesh distance to the other
  (libigl), so the value converges to the continuous Chamfer distance and has no floor from
  the sampling density (evaluation/chamfer.py: point_to_mesh_chamfer_cm).

torch is imported inside the functions that need it: importing this module stays cheap.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from typing import Any, Callable, NamedTuple

import numpy as np

from hoi_pipeline.checkpoints import pick_device
from hoi_pipeline.engine import distributed as dist
from hoi_pipeline.engine.progress import rate_and_eta
from hoi_pipeline.geometry.sdf import Grid, Normalisation, signed_distance, truncate_sdf, unit_cube_normalisation

DEFAULT_PADDING = 1.1
DEFAULT_TAU = 0.1


# ----------------------------------------------------------------------------- SDF grids


def normalised_grid(resolution: int, padding: float = DEFAULT_PADDING) -> Grid:
    """The SDF grid in the normalised frame: a cube of side ``padding`` centred on the origin."""
    return Grid(centre=(0.0, 0.0, 0.0), side=float(padding), resolution=int(resolution))


def box_grid(box_dims, resolution: int, padding: float = DEFAULT_PADDING) -> Grid:
    """The same grid in metres in the box frame of a box with side lengths ``box_dims`` (3,)."""
    return Grid(centre=(0.0, 0.0, 0.0), side=float(np.max(box_dims)) * float(padding), resolution=int(resolution))


class ShapeSdf(NamedTuple):
    """The SDF grid of one shape.

    sdf: (R, R, R) float32, normalised units, truncated to [-tau, tau], negative inside.
    normalisation: centre (3,) float64 in metres (the AABB centre) and scale (largest AABB
        side in metres): p_normalised = (p - centre) / scale.
    box_dims: (3,) float64 AABB side lengths in metres.
    """

    sdf: np.ndarray
    normalisation: Normalisation
    box_dims: np.ndarray


def mesh_to_sdf_grid(vertices, faces, resolution: int, padding: float = DEFAULT_PADDING,
                     tau: float = DEFAULT_TAU) -> ShapeSdf:
    """Truncated SDF of a triangle mesh on the voxel centres of its normalised grid.

    Distances are exact (libigl closest points); the sign is the fast winding number's, so
    open or self-intersecting meshes get sensible insides (hoi_pipeline.geometry.sdf).

    Args:
        vertices: (V, 3) float, metres, any frame (the result's box frame is its AABB's).
        faces: (F, 3) int.
        resolution: R voxels per axis.
        padding: grid side / largest AABB side (>= 1).
        tau: truncation in normalised units.

    Raises:
        EmptyMeshError, DegenerateMeshError: the mesh cannot have an SDF (message says why).
    """
    from hoi_pipeline.geometry.sdf import check_mesh

    vertices, faces = check_mesh(vertices, faces)
    norm = unit_cube_normalisation(vertices)
    if not norm.scale > 0:
        from hoi_pipeline.geometry.sdf import DegenerateMeshError

        raise DegenerateMeshError("mesh has zero extent")
    normalised = (vertices - norm.centre) / norm.scale
    points = normalised_grid(resolution, padding).points().reshape(-1, 3)
    sdf = signed_distance(points, normalised, faces).reshape((resolution,) * 3)
    dims = vertices.max(0) - vertices.min(0)
    return ShapeSdf(truncate_sdf(sdf, tau).astype(np.float32), norm, dims)


def grid_to_mesh(sdf: np.ndarray, box_dims, padding: float = DEFAULT_PADDING, level: float = 0.0):
    """Marching cubes of a normalised SDF grid, as a mesh in metres in the box frame.

    Args:
        sdf: (R, R, R) float, normalised units (as :func:`mesh_to_sdf_grid` or
            :func:`codes_to_sdf` give).
        box_dims: (3,) side lengths of the object box in metres; only the largest matters
            (the grid is the cube of side max(box_dims) * padding around the box centre).
        padding: the grid's padding.
        level: iso-level in normalised units.

    Returns:
        vertices (V, 3) float64, metres, box frame (centred on the box centre) and faces (F, 3)
        int64, wound outwards.

    Raises:
        NoSurfaceError: the grid never crosses ``level``.
    """
    from hoi_pipeline.geometry.meshing import sdf_to_mesh

    sdf = np.asarray(sdf, dtype=np.float64)
    scale = float(np.max(box_dims))
    return sdf_to_mesh(sdf * scale, level * scale, box_grid(box_dims, sdf.shape[0], padding))


def consensus_ranking(grids: np.ndarray, level: float = 0.0, fill_weight: float = 0.0) -> np.ndarray:
    """Samples of one object ranked by agreement with the others, highest first.

    The minimum-Bayes-risk choice among S sampled shapes: each sample's score is its mean
    occupancy IoU (voxels below ``level``) with the other S - 1, plus ``fill_weight`` x
    log(1 + its occupied voxels); ties keep the given order. Sampling from the transformer's
    distribution gives shapes whose log-probability favours sparse grids (the empty code is the
    most frequent), so the most likely sample is often not the best one; the consensus is the
    sample nearest to the distribution's centre. The fill term leans towards the fuller of the
    samples that agree: the free-running transformer leaves too many cells empty
    (docs/reconstruction.md), so a missing part is the commoner error than an extra one.

    Args:
        grids: (S, R, R, R) SDF grids of one object (e.g. clip_to_box'd), any units.
        level: occupancy threshold, the same units.
        fill_weight: >= 0, weight of the log occupied-voxel count (0: pure consensus).

    Returns:
        (S,) int64 sample indices.
    """
    occ = (np.asarray(grids) < level).reshape(len(grids), -1).astype(np.float32)
    inter = occ @ occ.T
    size = occ.sum(1)
    iou = inter / np.maximum(size[:, None] + size[None] - inter, 1.0)
    np.fill_diagonal(iou, 0.0)
    score = iou.sum(1) / max(len(grids) - 1, 1) + fill_weight * np.log1p(size)
    return np.argsort(-score, kind="stable").astype(np.int64)


def clip_to_box(sdf: np.ndarray, box_dims, padding: float = DEFAULT_PADDING, tau: float = DEFAULT_TAU) -> np.ndarray:
    """The shape of a normalised SDF grid intersected with its box: max(sdf, box SDF).

    An object lies inside its 3D box by the box's definition, so whatever a decoded grid puts
    outside the box (the grid is a cube of side max(dims) * padding: for a thin object most of
    it is outside) is not the object. CSG intersection of the two signed distances.

    Args:
        sdf: (..., R, R, R) float, normalised units (metres / max(box_dims)): one grid, or a
            stack of grids of the same box (the box's distance is computed once).
        box_dims: (3,) box side lengths in metres.
        padding: the grid's padding.
        tau: the grid's truncation: the box's distance is truncated the same way, so no
            level above tau gains a surface.

    Returns:
        (..., R, R, R) float32, the same units.
    """
    from hoi_pipeline.geometry.sdf import box_signed_distance

    sdf = np.asarray(sdf, np.float32)
    dims = np.asarray(box_dims, np.float64)
    scale = float(dims.max())
    points = box_grid(dims, sdf.shape[-1], padding).points() / scale
    box = np.minimum(box_signed_distance(points, dims / (2.0 * scale)), float(tau)).astype(np.float32)
    return np.maximum(sdf, box)


# ----------------------------------------------------------------------------- metrics


def occupancy_iou(pred_sdf, gt_sdf) -> float:
    """IoU of the occupancies sdf <= 0 of two grids of one shape ((R, R, R) each).

    Returns NaN when both are empty (nothing to compare), 0 when only one is.
    """
    pred, gt = np.asarray(pred_sdf) <= 0, np.asarray(gt_sdf) <= 0
    union = np.logical_or(pred, gt).sum()
    if union == 0:
        return float("nan")
    return float(np.logical_and(pred, gt).sum() / union)


def reconstruction_metrics(pred_sdf, gt_sdf, gt_vertices, gt_faces, normalisation: Normalisation,
                           padding: float, n_samples: int, rng: np.random.Generator) -> dict:
    """IoU and real-scale Chamfer of one reconstructed grid against its shape.

    Args:
        pred_sdf, gt_sdf: (R, R, R) normalised grids.
        gt_vertices, gt_faces: the true mesh, metres (the frame the normalisation was taken in).
        normalisation: the shape's (centre, scale).

    Returns:
        {"iou": float (NaN if both grids are empty), "chamfer_cm": float (NaN if the
        reconstruction has no surface), "error": "" or why Chamfer is NaN}.
    """
    from hoi_pipeline.evaluation.chamfer import point_to_mesh_chamfer_cm
    from hoi_pipeline.geometry.meshing import NoSurfaceError

    out = {"iou": occupancy_iou(pred_sdf, gt_sdf), "chamfer_cm": float("nan"), "error": ""}
    try:
        v, f = grid_to_mesh(pred_sdf, [normalisation.scale] * 3, padding)
    except NoSurfaceError as e:
        out["error"] = f"reconstruction has no surface: {e}"
        return out
    v = v + normalisation.centre
    out["chamfer_cm"] = point_to_mesh_chamfer_cm(v, f, gt_vertices, gt_faces, n_samples, rng)
    return out


# ----------------------------------------------------------------------------- the PVQ-VAE


@dataclass(frozen=True)
class TrainConfig:
    """Training of the PVQ-VAE (the model's own architecture is ``model``).

    steps, batch_size: optimisation steps and shapes per step.
    points_per_shape: query points per shape and step (voxel centres of its grid).
    surface_fraction: share of them drawn from the band of unsaturated voxels |sdf| < tau
        (near the surface); the rest uniformly over the grid.
    lr, lr_final: Adam learning rate, warmed up linearly over ``warmup`` steps, then cosine
        down to lr * lr_final.
    vq_weight: weight of the codebook + commitment loss beside the L1 reconstruction loss.
    sign_weight, sign_sharpness: weight of a binary cross-entropy on the occupancy (logit
        -sharpness * SDF / tau) beside L1: walls thinner than a voxel give grid values of a
        millimetre below zero, where an L1-small error flips the sign and loses the wall.
    kmeans_init: set the codebook by k-means on the encoder outputs of the first batches.
    restart_every: every so many steps, entries unused since the last restart are moved onto
        badly served encoder outputs (0: never); no restarts after restart_until * steps, so
        the codebook settles before the end.
    flip_x: augment by mirroring x (the canonical frame's left/right).
    eval_every, val_max: validate every so many steps (and at the end) on at most val_max
        validation shapes; the best validation IoU's weights are the result.
    seed: every random draw (init, batches, points, restarts) derives from it.

    No defaults: the train_pvqvae stage's params are the one source of these values and their
    reasons (stages/train_pvqvae.py: train_config builds this from them).
    """

    model: Any  # PVQVAEConfig, or its fields as a dict
    steps: int
    batch_size: int
    points_per_shape: int
    surface_fraction: float
    lr: float
    lr_final: float
    warmup: int
    vq_weight: float
    sign_weight: float
    sign_sharpness: float
    kmeans_init: bool
    restart_every: int
    restart_until: float
    flip_x: bool
    eval_every: int
    val_max: int
    log_every: int
    seed: int


def build_model(cfg, seed: int = 0):
    """A freshly initialised PVQVAE of config ``cfg``, deterministic in ``seed`` (the global
    RNG is forked, so callers' random state is left alone)."""
    import torch

    from hoi_pipeline.shape_prior.pvqvae import PVQVAE

    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return PVQVAE(cfg)


def load_model(checkpoint: dict, device: str = "cpu"):
    """The PVQVAE of a checkpoint dict, in eval mode on ``device``: the dict
    :func:`train_pvqvae` returns, or a hoi_pipeline.checkpoints file's content (both hold
    "config", the PVQVAEConfig fields, and "state", the state dict)."""
    from hoi_pipeline.shape_prior.pvqvae import PVQVAEConfig

    model = build_model(PVQVAEConfig(**checkpoint["config"]))
    model.load_state_dict(checkpoint["state"])
    return model.to(device).eval()


def codebook_stats(codes, n_codes: int) -> dict:
    """Usage of a codebook by a set of codes (any shape of ints in [0, n_codes)).

    Returns {"codes_used": distinct entries used, "codebook_size": n_codes, "usage": used /
    size, "perplexity": exp(entropy of the usage histogram) (n_codes if uniform, 1 if a single
    entry)}.
    """
    codes = np.asarray(codes).reshape(-1).astype(np.int64)
    counts = np.bincount(codes, minlength=n_codes).astype(np.float64)
    used = int((counts > 0).sum())
    p = counts[counts > 0] / max(1.0, counts.sum())
    perplexity = float(np.exp(-(p * np.log(p)).sum())) if len(p) else 0.0
    return {"codes_used": used, "codebook_size": int(n_codes), "usage": used / n_codes, "perplexity": perplexity}


def _batches(model, grids, batch: int, device: str):
    import torch

    tau = model.cfg.tau
    for s in range(0, len(grids), batch):
        x = torch.as_tensor(np.asarray(grids[s:s + batch], dtype=np.float32), device=device)
        yield s, (x / tau).clamp(-1, 1)[:, None]


def encode_sdf(model, grids, device: str = "cpu", batch: int = 32) -> np.ndarray:
    """Codebook indices of SDF grids.

    Args:
        model: a PVQVAE (eval mode) on ``device``.
        grids: (S, R, R, R) float, normalised units (any array-like indexable by slices).

    Returns:
        (S, k, k, k) int16 codes in [0, N).
    """
    out = []
    for _, x in _batches(model, grids, batch, device):
        out.append(model.encode_codes(x).cpu().numpy().astype(np.int16))
    k = model.cfg.cells
    return np.concatenate(out) if out else np.zeros((0, k, k, k), np.int16)


def empty_code(model, device: str = "cpu") -> int:
    """The code the PVQ-VAE gives a cell with no matter (an SDF grid at +tau everywhere): the
    commonest code of the corpus, the one free-running decoding over-produces."""
    R, tau = model.cfg.resolution, model.cfg.tau
    codes = encode_sdf(model, np.full((1, R, R, R), tau, np.float32), device)
    values = np.unique(codes)
    if len(values) != 1:
        raise ValueError(f"the PVQ-VAE encodes an empty grid to {len(values)} different codes")
    return int(values[0])


def codes_to_sdf(model, codes, resolution: int | None = None, device: str = "cpu", batch: int = 8) -> np.ndarray:
    """Decode codebook indices to SDF grids.

    Args:
        model: a PVQVAE on ``device``.
        codes: (S, k, k, k) int in [0, N).
        resolution: voxels per axis of the output (default: the model's R); the decoder is
            implicit, so any resolution samples the same field over the same cube.

    Returns:
        (S, R', R', R') float32 SDF in normalised units, clamped to [-tau, tau], at the voxel
        centres of the normalised grid (negative inside; [i, j, k] <-> (x, y, z)).
    """
    import torch

    codes = np.asarray(codes)
    res = resolution or model.cfg.resolution
    if codes.size and (codes.min() < 0 or codes.max() >= model.cfg.n_codes):
        raise ValueError(f"codes span [{codes.min()}, {codes.max()}], outside [0, {model.cfg.n_codes})")
    out = []
    with torch.no_grad():
        for s in range(0, len(codes), batch):
            c = torch.as_tensor(codes[s:s + batch].astype(np.int64), device=device)
            y = model.decode_codes(c, res).clamp(-1, 1) * model.cfg.tau
            out.append(y.cpu().numpy().astype(np.float32))
    return np.concatenate(out) if out else np.zeros((0, res, res, res), np.float32)


def reconstruct(model, grids, device: str = "cpu", batch: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """Encode then decode: (codes (S, k, k, k) int16, sdf (S, R, R, R) float32 normalised)."""
    codes = encode_sdf(model, grids, device, batch)
    return codes, codes_to_sdf(model, codes, device=device, batch=batch)


def _sample_points(x, n: int, surface_fraction: float, generator):
    """Query points on the voxel centres of a batch of grids x (B, 1, R, R, R) in [-1, 1]:
    returns (points (B, n, 3) grid coordinates, targets (B, n))."""
    import torch

    b, r = x.shape[0], x.shape[-1]
    flat = x.reshape(b, -1)
    n_band = int(round(n * surface_fraction))
    gen_dev = generator.device
    idx = torch.randint(r**3, (b, n - n_band), generator=generator, device=gen_dev).to(x.device)
    if n_band:
        band = (flat.abs() < 0.999).float().to(gen_dev)
        band = band + 1e-6 * (band.sum(1, keepdim=True) == 0).float()  # no band: uniform
        near = torch.multinomial(band, n_band, replacement=True, generator=generator).to(x.device)
        idx = torch.cat([idx, near], dim=1)
    i, j, k = idx // (r * r), (idx // r) % r, idx % r
    pts = (torch.stack([i, j, k], -1).to(x.dtype) + 0.5) * (2.0 / r) - 1.0
    return pts, torch.gather(flat, 1, idx)


def _evaluate(model, grids, device: str) -> dict:
    model.eval()
    codes, rec = reconstruct(model, grids, device)
    gt = np.asarray(grids, dtype=np.float32)
    ious = [occupancy_iou(a, b) for a, b in zip(rec, gt)]
    stats = codebook_stats(codes, model.cfg.n_codes)
    model.train()
    return {"iou": float(np.nanmean(ious)) if np.isfinite(ious).any() else float("nan"),
            "l1": float(np.abs(rec - gt).mean() / model.cfg.tau), **stats}


def train_pvqvae(grids_train, grids_val, config: TrainConfig, device: str = "auto",
                 log: Callable[[str], None] = print, resume: dict | None = None,
                 save: Callable[[dict], None] | None = None, save_every: int = 0) -> tuple[dict, dict]:
    """Train the PVQ-VAE on SDF grids; keep the weights of the best validation IoU.

    Args:
        grids_train: (S, R, R, R) float (float16 is kept as is in memory), normalised units
            (as :func:`mesh_to_sdf_grid`).
        grids_val: (S_val, R, R, R) float; may be empty (then the last weights are kept).
        config: the TrainConfig (its ``model`` the architecture; R must match the grids).
        device: 'auto' (GPU if present), 'cpu' or 'cuda'.
        log: progress lines go here.
        resume: a state that ``save`` was given by an interrupted run of the same call: the
            run continues from it and ends as the uninterrupted run would have (same batches,
            points and restarts; bit-identical on CPU).
        save: called with the complete training state (a dict of tensors and plain values,
            fit for torch.save) every ``save_every`` steps.

    Data-parallel (hoi_pipeline/engine/distributed.py: launched in N processes): every process
    draws the global batch, its flips and points from the same generator and trains on its
    shard of the shapes; gradients are averaged, the codebook restarts see the whole batch's
    encoder outputs and usage counts, and the logged numbers are the whole batch's. So N
    processes at ``batch_size`` B follow one process at B to float rounding. Rank 0 validates
    and saves; ``resume`` is rank 0's. The batch (``batch_size``, or the shape count if fewer)
    must split into equal shards.

    Returns:
        checkpoint: {"format", "config" (PVQVAEConfig as dict), "train_config", "state"
        (CPU tensors), "best_step", "best_val"} - :func:`load_model` rebuilds the model.
        history: dict of 1-D numpy arrays: per logged step "step", "loss", "recon", "vq",
        "batch_used", "restarted", "seconds" (training wall time so far), "cpu_seconds" (this
        process's CPU time so far, all threads: the work, whatever else loads the machine); per evaluation
        "eval_step", "val_iou", "val_l1", "val_used", "val_perplexity".
    """
    import copy

    import torch

    from hoi_pipeline.shape_prior.pvqvae import PVQVAEConfig

    cfg_m = config.model
    if isinstance(cfg_m, dict):
        cfg_m = PVQVAEConfig(**cfg_m)
    device = pick_device(device)
    grids_train = np.asarray(grids_train)
    if grids_train.dtype not in (np.float16, np.float32):
        grids_train = grids_train.astype(np.float32)
    grids_val = np.asarray(grids_val, dtype=np.float32)[: config.val_max]
    if grids_train.ndim != 4 or grids_train.shape[1:] != (cfg_m.resolution,) * 3:
        raise ValueError(f"training grids have shape {grids_train.shape}; the model wants (S, {cfg_m.resolution}, "
                         f"{cfg_m.resolution}, {cfg_m.resolution})")
    if len(grids_train) == 0:
        raise ValueError("no training grids")
    if min(config.batch_size, len(grids_train)) % dist.world_size():
        raise ValueError(f"a batch of {min(config.batch_size, len(grids_train))} shapes does not split into "
                         f"{dist.world_size()} equal shards")
    gen = torch.Generator().manual_seed(config.seed)
    model = build_model(cfg_m, config.seed).to(device).train()
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    q = model.quantizer

    def lr_at(step: int) -> float:
        if step < config.warmup:
            return config.lr * (step + 1) / config.warmup
        t = (step - config.warmup) / max(1, config.steps - config.warmup)
        return config.lr * (config.lr_final + (1 - config.lr_final) * 0.5 * (1 + math.cos(math.pi * t)))

    train_t = torch.as_tensor(grids_train)
    n = len(train_t)
    st = {"order": torch.randperm(n, generator=gen), "cursor": 0, "step": 0, "elapsed": 0.0, "cpu": 0.0,
          "best_val": -1.0, "best_step": -1, "best_state": None, "restarted": 0,
          "hist": {k: [] for k in ("step", "loss", "recon", "vq", "batch_used", "restarted", "seconds", "cpu_seconds",
                                   "eval_step", "val_iou", "val_l1", "val_used", "val_perplexity")}}

    def next_batch():
        b = min(config.batch_size, n)
        if st["cursor"] + b > n:
            st["order"], st["cursor"] = torch.randperm(n, generator=gen), 0
        idx = st["order"][st["cursor"]:st["cursor"] + b]
        st["cursor"] += b
        x = (train_t[idx].float() / cfg_m.tau).clamp(-1, 1)
        if config.flip_x:
            flip = torch.rand(len(idx), generator=gen) < 0.5
            x[flip] = x[flip].flip(1)
        return x[:, None].to(device)

    resume = dist.broadcast_object(resume)
    if resume is not None:
        model.load_state_dict(resume["model"])
        opt.load_state_dict(resume["optimizer"])
        gen.set_state(resume["generator"])
        st.update({k: v for k, v in resume.items() if k not in ("model", "optimizer", "generator")})
        log(f"resuming at step {st['step']} of {config.steps}")
    elif config.kmeans_init:
        with torch.no_grad():
            flat = torch.cat([q.flatten(model.encode(next_batch())) for _ in range(4)])
        q.kmeans_init(flat, gen)
        log(f"k-means init of {cfg_m.n_codes} codes on {len(flat)} cell vectors")
    dist.broadcast_module(model)  # every process starts from rank 0's weights
    hist = st["hist"]

    def evaluate(step: int) -> None:
        if len(grids_val) == 0 or not dist.is_main():
            return
        ev = _evaluate(model, grids_val, device)
        for k, v in (("eval_step", step), ("val_iou", ev["iou"]), ("val_l1", ev["l1"]),
                     ("val_used", ev["codes_used"]), ("val_perplexity", ev["perplexity"])):
            hist[k].append(v)
        tag = ""
        if ev["iou"] > st["best_val"]:
            st.update(best_val=ev["iou"], best_step=step,
                      best_state=copy.deepcopy({k: v.detach().cpu() for k, v in model.state_dict().items()}))
            tag = " (best)"
        log(f"step {step}: val IoU {ev['iou']:.4f}, L1/tau {ev['l1']:.4f}, codes used {ev['codes_used']}/"
            f"{cfg_m.n_codes}, perplexity {ev['perplexity']:.1f}{tag}")

    t0 = time.perf_counter() - st["elapsed"]
    c0 = time.process_time() - st["cpu"]
    while st["step"] < config.steps:
        step = st["step"]
        for g in opt.param_groups:
            g["lr"] = lr_at(step)
        x = next_batch()
        pts, target = _sample_points(x, config.points_per_shape, config.surface_fraction, gen)
        rows = dist.shard(len(x))  # this process's shapes of the global batch
        x, pts, target = x[rows], pts[rows], target[rows]
        z = model.encode(x)
        qz, codes, vq_loss = q(z)
        pred = model.decode_points(qz, pts)
        recon = (pred - target).abs().mean()
        loss = recon + config.vq_weight * vq_loss
        if config.sign_weight:
            occupied = (target <= 0).to(pred.dtype)
            loss = loss + config.sign_weight * torch.nn.functional.binary_cross_entropy_with_logits(
                -config.sign_sharpness * pred, occupied)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        dist.average_gradients(model.parameters())
        opt.step()
        if config.restart_every and (step + 1) % config.restart_every == 0 and step < config.restart_until * config.steps:
            dist.total(q.usage)  # the whole batch's counts and encoder outputs
            st["restarted"] += q.restart_dead(dist.gather_rows(q.flatten(z.detach())), gen)
        if step % config.log_every == 0 or step == config.steps - 1:
            used = int(torch.unique(dist.gather_rows(codes)).numel())
            loss, recon, vq_loss = (torch.tensor(dist.mean(t.item())) for t in (loss, recon, vq_loss))
            for k, v in (("step", step), ("loss", loss.item()), ("recon", recon.item()), ("vq", vq_loss.item()),
                         ("batch_used", used), ("restarted", st["restarted"]),
                         ("seconds", time.perf_counter() - t0), ("cpu_seconds", time.process_time() - c0)):
                hist[k].append(v)
            log(f"step {step}: loss {loss.item():.4f} (L1/tau {recon.item():.4f}, vq {vq_loss.item():.4f}), "
                f"codes in batch {used}, restarted {st['restarted']}, {time.perf_counter() - t0:.0f} s, "
                + rate_and_eta(step + 1, config.steps, time.perf_counter() - t0, "steps"))
            st["restarted"] = 0
        if (step + 1) % config.eval_every == 0 and step + 1 < config.steps:
            evaluate(step + 1)
        st["step"] = step + 1
        if save is not None and save_every and st["step"] % save_every == 0 and st["step"] < config.steps \
                and dist.is_main():
            st["elapsed"], st["cpu"] = time.perf_counter() - t0, time.process_time() - c0
            save({**st, "model": model.state_dict(), "optimizer": opt.state_dict(), "generator": gen.get_state()})
    evaluate(config.steps)
    if st["best_state"] is None:
        st.update(best_step=config.steps, best_state={k: v.detach().cpu() for k, v in model.state_dict().items()})
    checkpoint = {
        "format": 1,
        "config": asdict(cfg_m),
        "train_config": {k: v for k, v in asdict(config).items() if k != "model"},
        "state": st["best_state"],
        "best_step": st["best_step"],
        "best_val": st["best_val"],
    }
    history = {k: np.asarray(v) for k, v in hist.items()}
    return checkpoint, history
