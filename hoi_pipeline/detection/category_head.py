"""CategoryHead: the object's category from a full-resolution crop around its detected box.

A small CNN (four stages of two 3x3 convolutions with BatchNorm, each but the last followed by a
2x2 max-pool, then a global average pool, dropout and a linear layer) over an RGB crop
(hoi_pipeline.detection.object_crops). detect fuses its log-probabilities with the detector's
(stages/detect.py, ``category_fusion``).
"""

from __future__ import annotations

import torch
from torch import nn

from hoi_pipeline.detection.boxes3d import N_CATEGORIES


def _stage(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(c_in, c_out, 3, 1, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True),
                         nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False), nn.BatchNorm2d(c_out), nn.ReLU(inplace=True))


class CategoryHead(nn.Module):
    """(B, 3, S, S) float crops (uint8 / 255 - 0.5: :func:`to_input`) -> (B, n_categories) logits.

    Widths w, 2w, 4w, 4w. ``crop_size`` (S, pixels) and ``context`` (the crop's side over the
    projected box's, object_crops.crop_squares) say how its crops are made; they travel in its
    checkpoint's config with the rest of its kwargs.
    """

    def __init__(self, width: int = 24, n_categories: int = N_CATEGORIES, dropout: float = 0.3, crop_size: int = 48,
                 context: float = 1.6):
        super().__init__()
        w = width
        self.crop_size, self.context = crop_size, context
        self.features = nn.Sequential(_stage(3, w), nn.MaxPool2d(2), _stage(w, 2 * w), nn.MaxPool2d(2),
                                      _stage(2 * w, 4 * w), nn.MaxPool2d(2), _stage(4 * w, 4 * w),
                                      nn.AdaptiveAvgPool2d(1), nn.Flatten())
        self.classify = nn.Sequential(nn.Dropout(dropout), nn.Linear(4 * w, n_categories))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.classify(self.features(x))


def to_input(crops) -> torch.Tensor:
    """(B, S, S, 3) uint8 crops -> (B, 3, S, S) float32 in [-0.5, 0.5]."""
    return torch.as_tensor(crops).permute(0, 3, 1, 2).float() / 255.0 - 0.5


def log_probs(model: CategoryHead, crops, batch_size: int = 256) -> torch.Tensor:
    """(B, S, S, 3) uint8 crops -> (B, n_categories) log-probabilities, the mean of those of each
    crop and of its mirror image (a category does not change in a mirror); model in eval mode."""
    with torch.no_grad():
        out = []
        for s in range(0, len(crops), batch_size):
            x = to_input(crops[s:s + batch_size]).to(next(model.parameters()).device)
            out.append(((model(x).log_softmax(1) + model(x.flip(3)).log_softmax(1)) / 2).cpu())
        return torch.cat(out) if out else torch.zeros(0, model.classify[-1].out_features)
