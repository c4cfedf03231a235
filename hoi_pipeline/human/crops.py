"""The body regressor's input crops of a split's frames (human/fitting.py's perspective crops),
around the person's 3D box, detect's, or the person mask."""

from __future__ import annotations

import numpy as np

from hoi_pipeline.human import fitting

CROP_SOURCES = ("box", "mask", "detect")


def make_crops(g, start: int, end: int, source: str, size: int, margin: float, detect=None):
    """Crops of frames [start, end) of a dataset split group: (uint8 (B, S, S, 3), [fitting.Crop]).

    Args:
        g: the dataset split group (or a mapping of its arrays): image, K, and the human_box_*
            fields for ``source`` 'box', human_mask for 'mask'.
        source: one of :data:`CROP_SOURCES`. 'detect' crops around the human boxes of ``detect``
            (detect's data.zarr group, same split) instead of the dataset's, so nothing but the
            image and K is read from the dataset.
        size: crop side S, pixels; margin: the crop's side over the person's extent.
    """
    parts = ("center", "dims", "R")
    box = [] if source == "detect" else [f"human_box_{k}" for k in parts]
    fields = ["image", "K"] + box + (["human_mask"] if source == "mask" else [])
    frames = {f: np.asarray(g[f][start:end]) for f in fields}
    if source == "detect":
        frames.update({f"human_box_{k}": np.asarray(detect[f"human/{k}"][start:end]) for k in parts})
        source = "box"
    crops, pixels = [], np.empty((end - start, size, size, 3), np.uint8)
    for i in range(end - start):
        c = fitting.perspective_crop(fitting.frame_crop_points(frames, i, source), frames["K"][i], size, margin)
        pixels[i] = fitting.warp_crop(frames["image"][i], c)
        crops.append(c)
    return pixels, crops
