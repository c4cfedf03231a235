"""Decoding objects with the trained models: train_decoder's transformer and train_pvqvae's
PVQ-VAE checked to fit together, the objects of a split cut into batches, and one batch decoded
to codes and SDF grids on a worker (the models loaded once per worker process).

Shapes: B objects of a batch, S samples per object, k cells per axis (M = k^3), R voxels per axis
of the decoded SDF, J body joints.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from hoi_pipeline import checkpoints
from hoi_pipeline.engine.errors import MissingInputError

_MODELS: dict = {}  # per worker process: checkpoint digest -> (transformer model, PVQ-VAE, its empty code)


def load_checkpoints(tf_path: str | Path, pv_path: str | Path) -> tuple[dict, dict, str]:
    """train_decoder's HOICodeModel and train_pvqvae's PVQVAE checkpoints, checked to share the
    codebook size N, the cells per axis k and the grid padding.

    Returns:
        (transformer checkpoint, PVQ-VAE checkpoint, the sha256 of the two files' bytes, which
        names the pair for :func:`decode_batch`'s per-process model cache).
    """
    tf_path, pv_path = Path(tf_path), Path(pv_path)
    tf_ckpt = checkpoints.load_checkpoint(tf_path, "HOICodeModel")
    pv_ckpt = checkpoints.load_checkpoint(pv_path, "PVQVAE")
    digest = hashlib.sha256(tf_path.read_bytes() + pv_path.read_bytes()).hexdigest()
    tcfg, pcfg = tf_ckpt["config"]["transformer"], pv_ckpt["config"]
    if (tcfg["n_codes"], tcfg["cells"]) != (pcfg["n_codes"], pcfg["cells"]):
        raise MissingInputError(f"decode: the transformer is for N={tcfg['n_codes']}, k={tcfg['cells']}, the "
                                f"PVQ-VAE has N={pcfg['n_codes']}, k={pcfg['cells']}")
    padding = float(pv_ckpt["data"]["padding"])
    if abs(float(tf_ckpt["config"]["padding"]) - padding) > 1e-9:
        raise MissingInputError(f"decode: the transformer's cell grid has padding {tf_ckpt['config']['padding']}, "
                                f"the PVQ-VAE's SDF grid {padding}")
    return tf_ckpt, pv_ckpt, digest


def check_joints(tf_ckpt: dict, n_joints: int) -> None:
    """Refuse body joints (J of them) other than the transformer was trained on."""
    expected = tf_ckpt["config"].get("body_joints", tf_ckpt["config"]["transformer"]["n_joints"])
    if n_joints != expected:
        raise MissingInputError(f"decode: the transformer expects {expected} body joints, got {n_joints}")


def decode_items(images, K, cond: dict, model_cfg: dict, batch: int, n: int | None = None) -> list[dict]:
    """The first ``n`` objects (all by default) cut into :func:`decode_batch` items of ``batch``.

    Args:
        images: (N, H, W, 3) uint8 full-resolution images (a zarr array is read a batch at a time).
        K: (N, 3, 3) their intrinsics.
        cond: placement.object_boxes.boxes_and_joints' "centre", "dims", "R", "joints", "category".
        model_cfg: the transformer checkpoint's config: what the CNN reads (the frame resized, or
            a crop around the box: reconstruction.image_inputs).

    Returns:
        [{"start", "images" (B, h, w, 3) uint8 the CNN's inputs, "K" (B, 3, 3) float32 their
        intrinsics, "centre", "R", "dims", "joints", "category" (B,) int64}, ...].
    """
    from hoi_pipeline.reconstruction.image_inputs import decoder_images

    n = len(images) if n is None else n
    items = []
    for s in range(0, n, batch):
        e = min(n, s + batch)
        small, K_small = decoder_images(np.asarray(images[s:e]), np.asarray(K[s:e]), cond["centre"][s:e],
                                        cond["R"][s:e], cond["dims"][s:e], model_cfg)
        items.append({"start": s, "images": small, "K": K_small, "centre": cond["centre"][s:e],
                      "R": cond["R"][s:e], "dims": cond["dims"][s:e], "joints": cond["joints"][s:e],
                      "category": cond["category"][s:e].astype(np.int64)})
    return items


def _models(digest: str, tf_ckpt: dict, pv_ckpt: dict, device: str, threads: int):
    if digest not in _MODELS:
        import torch

        from hoi_pipeline.reconstruction import decoder_training
        from hoi_pipeline.shape_prior import sdf_prior

        if threads > 0:
            torch.set_num_threads(threads)
        _MODELS.clear()
        pvqvae = sdf_prior.load_model(pv_ckpt, device)
        _MODELS[digest] = (decoder_training.load_model(tf_ckpt, device), pvqvae, sdf_prior.empty_code(pvqvae, device))
    return _MODELS[digest]


def decode_batch(digest: str, tf_ckpt: dict, pv_ckpt: dict, settings: dict, item: dict) -> dict:
    """One batch of objects (runs on a worker; the item carries its inputs by value).

    Args:
        digest: names the checkpoint pair (:func:`load_checkpoints`); a worker keeps the models
            of the last digest it saw.
        settings: {"device", "threads" (torch CPU threads, 0 = torch's default), "seed",
            "samples" S, "order" (the transformer's generation order, "raster" | "random"),
            "strategy" ("greedy" | "topk"), "top_k", "temperature", "resolution" (R; 0 = the
            PVQ-VAE's), "empty_bias" (b: subtract b from the empty cell code's logit), and
            optionally "zero_pose" (the joint distances zeroed: bench/conditioning.py's ablation)}.
        item: a :func:`decode_items` item: images (B, h, w, 3) uint8 at the CNN size, K (B, 3, 3),
            centre (B, 3), R (B, 3, 3), dims (B, 3), joints (B, J, 3), category (B,) (read by
            category-conditioned models), start (index of the first object, seeds the draws);
            optionally "objects" (a, b): decode objects a .. b - 1 of the item only, with the
            tokens the whole item gives them (every draw of the item's generator is taken, the
            item's rows of them used), so that an item can be cut into tasks for more workers.

    Returns:
        {"codes" (b - a, S, k, k, k) int16, "log_prob" (b - a, S) float64, "order" (b - a, S, M)
        int16, "sdf" (b - a, S, R, R, R) float16}, the S samples of each object sorted by
        log_prob, most likely first (a, b = 0, B without "objects").
    """
    import torch

    from hoi_pipeline.reconstruction import decoder_training, decoding
    from hoi_pipeline.shape_prior import sdf_prior

    device = checkpoints.pick_device(settings["device"])
    model, pvqvae, empty = _models(digest, tf_ckpt, pv_ckpt, device, settings["threads"])
    gen = torch.Generator().manual_seed(int(settings["seed"]) * 1_000_003 + int(item["start"]))
    S = int(settings["samples"])
    a, b = item.get("objects", (0, len(item["images"])))
    B = b - a
    k, n_codes = model.transformer.config.cells, model.transformer.config.n_codes
    with torch.inference_mode():
        images = torch.as_tensor(item["images"][a:b], device=device).permute(0, 3, 1, 2).float() / 255.0
        f = lambda v: torch.as_tensor(np.asarray(v[a:b], np.float32), device=device)  # noqa: E731
        cond = decoder_training.condition(model, images, f(item["K"]), f(item["centre"]), f(item["R"]),
                                          f(item["dims"]), f(item["joints"]), item["category"][a:b],
                                          zero_pose=bool(settings.get("zero_pose", False)))
        # the draws of the whole item, in its order: its orders first, then top-k's noise
        order = decoding.sample_orders(settings["order"], k, len(item["images"]), S, gen)[a:b]
        noise = None
        if settings["strategy"] == "topk":
            noise = decoding.draw_noise(k ** 3, len(item["images"]) * S, min(int(settings["top_k"]), n_codes), gen,
                                        device)[:, a * S:b * S]
        bias = None
        if settings["empty_bias"]:
            bias = torch.zeros(n_codes, device=device)
            bias[empty] = -float(settings["empty_bias"])
        out = decoding.decode(model, cond, order.to(device), strategy=settings["strategy"], top_k=settings["top_k"],
                              temperature=settings["temperature"], samples=S, generator=gen, code_bias=bias,
                              noise=noise)
    log_prob = out.log_prob.cpu().numpy()
    rank = np.argsort(-log_prob, axis=1, kind="stable")
    codes = np.take_along_axis(out.codes.cpu().numpy(), rank[..., None], 1)
    orders = np.take_along_axis(out.order.cpu().numpy(), rank[..., None], 1)
    log_prob = np.take_along_axis(log_prob, rank, 1)
    grids = codes.reshape(B * S, k, k, k)
    sdf = sdf_prior.codes_to_sdf(pvqvae, grids, settings["resolution"] or None, device=device, batch=8)
    res = sdf.shape[-1]
    return {"codes": codes.reshape(B, S, k, k, k).astype(np.int16), "log_prob": log_prob.astype(np.float64),
            "order": orders.astype(np.int16), "sdf": sdf.reshape(B, S, res, res, res).astype(np.float16)}
