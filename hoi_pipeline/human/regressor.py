"""Body regressor: a person crop -> Anny pose, phenotypes and a weak-perspective crop camera.

A small hand-written ResNet (basic blocks, BatchNorm) followed by an MLP head. Pure torch
nn.Modules: tensors in, tensors out, no I/O (docs/CONVENTIONS.md).

Outputs, for a batch of B crops (see hoi_pipeline/human/fitting.py for the frames):

- ``root_6d`` (B, 6): root (pelvis) rotation in the CROP camera's frame, 6D (first two
  columns of the matrix, hoi_pipeline.geometry.rotation). The crop camera is the regressor's own
  camera: a pinhole looking through the crop centre (human/fitting.py Crop).
- ``bones_6d`` (B, n_bones, 6): Anny local-ref rotations of MAIN_BONES, 6D.
- ``phenotypes`` (B, n_phenotypes) in (0, 1) (sigmoid).
- ``cam`` (B, 3): weak-perspective camera (s, tx, ty) of the crop, PARE's convention: a
  root-relative point X (metres) lands at normalised crop coordinates s (X_xy + (tx, ty)), the
  crop spanning [-1, 1]; s > 0 (exp of the raw output).
- ``root_R`` (B, 3, 3) and ``bones_R`` (B, n_bones, 3, 3): the 6D outputs as rotation matrices.
"""

from __future__ import annotations

import torch
from torch import nn

from hoi_pipeline.geometry.rotation import rotation_6d_to_matrix

N_BONES = 21
N_PHENOTYPES = 6


class BasicBlock(nn.Module):
    """Two 3x3 convs with BatchNorm and a residual connection: (B, c_in, H, W) ->
    (B, c_out, H / stride, W / stride)."""

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = nn.BatchNorm2d(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = nn.BatchNorm2d(c_out)
        self.shortcut = None
        if stride != 1 or c_in != c_out:
            self.shortcut = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), nn.BatchNorm2d(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = torch.relu(self.bn1(self.conv1(x)))
        y = self.bn2(self.conv2(y))
        return torch.relu(y + (x if self.shortcut is None else self.shortcut(x)))


class Backbone(nn.Module):
    """Stem and four stages of basic blocks with channel multipliers 1, 2, 4, 8 and strides
    1, 2, 2, 2, then global average pooling. The stem is one 3x3 stride-2 conv, or with
    ``stem_stride=4`` two of them (width / 2 then width channels), ResNet's early downsampling
    that keeps a CPU step cheap.

    (B, 3, S, S) float -> (B, 8 * width) features; S must be a multiple of 8 * stem_stride.
    """

    def __init__(self, width: int = 32, blocks: tuple[int, ...] = (1, 1, 1, 1), stem_stride: int = 4):
        super().__init__()
        if stem_stride == 2:
            self.stem = nn.Sequential(nn.Conv2d(3, width, 3, 2, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU())
        elif stem_stride == 4:
            half = max(8, width // 2)
            self.stem = nn.Sequential(nn.Conv2d(3, half, 3, 2, 1, bias=False), nn.BatchNorm2d(half), nn.ReLU(),
                                      nn.Conv2d(half, width, 3, 2, 1, bias=False), nn.BatchNorm2d(width), nn.ReLU())
        else:
            raise ValueError(f"stem_stride {stem_stride} is not 2 or 4")
        layers, c_in = [], width
        for i, n in enumerate(blocks):
            c_out = width * 2**i
            for j in range(n):
                layers.append(BasicBlock(c_in, c_out, stride=(1 if i == 0 else 2) if j == 0 else 1))
                c_in = c_out
        self.stages = nn.Sequential(*layers)
        self.out_channels = c_in

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.stages(self.stem(x)).mean(dim=(2, 3))


class HumanRegressor(nn.Module):
    """Crop -> body parameters and crop camera (module docstring for the outputs).

    Args:
        input_size: crop side S in pixels (a multiple of 8 * stem_stride); recorded for the caller.
        width: channels of the first stage (the last has 8 x width).
        blocks: basic blocks per stage.
        stem_stride: 2 or 4 (Backbone).
        hidden: width of the MLP head.
        n_bones, n_phenotypes: sizes of the outputs.

    Input: (B, 3, S, S) float RGB in [0, 1] (normalised inside).
    """

    def __init__(self, input_size: int = 96, width: int = 32, blocks: tuple[int, ...] = (1, 1, 1, 1),
                 hidden: int = 512, n_bones: int = N_BONES, n_phenotypes: int = N_PHENOTYPES,
                 stem_stride: int = 4):
        super().__init__()
        if input_size % (8 * stem_stride):
            raise ValueError(f"input_size {input_size} is not a multiple of {8 * stem_stride}")
        self.input_size, self.n_bones, self.n_phenotypes = input_size, n_bones, n_phenotypes
        self.backbone = Backbone(width, tuple(blocks), stem_stride)
        self.n_out = 6 * (1 + n_bones) + n_phenotypes + 3
        self.head = nn.Sequential(nn.Linear(self.backbone.out_channels, hidden), nn.ReLU(),
                                  nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, self.n_out))
        nn.init.normal_(self.head[-1].weight, std=1e-3)
        nn.init.zeros_(self.head[-1].bias)
        self.register_buffer("pixel_mean", torch.tensor([0.5, 0.5, 0.5]).view(1, 3, 1, 1))
        self.register_buffer("pixel_std", torch.tensor([0.25, 0.25, 0.25]).view(1, 3, 1, 1))

    @torch.no_grad()
    def set_output_bias(self, root_6d: torch.Tensor, bones_6d: torch.Tensor, phenotypes: torch.Tensor,
                        cam: torch.Tensor) -> None:
        """Start the head at a mean prediction (the training set's mean targets, say).

        root_6d (6,), bones_6d (n_bones, 6), phenotypes (n_phenotypes,) in (0, 1), cam (3,) with s > 0.
        """
        p = phenotypes.clamp(1e-3, 1 - 1e-3)
        cam_raw = torch.cat([cam[:1].log(), cam[1:]])
        self.head[-1].bias.copy_(torch.cat([root_6d.reshape(-1), bones_6d.reshape(-1),
                                            torch.log(p / (1 - p)), cam_raw]).to(self.head[-1].bias))

    def forward(self, crops: torch.Tensor) -> dict[str, torch.Tensor]:
        """crops (B, 3, S, S) float in [0, 1] -> dict of outputs (module docstring)."""
        raw = self.head(self.backbone((crops - self.pixel_mean) / self.pixel_std))
        b, nb, npheno = raw.shape[0], self.n_bones, self.n_phenotypes
        root_6d = raw[:, :6]
        bones_6d = raw[:, 6:6 * (1 + nb)].reshape(b, nb, 6)
        pheno_raw = raw[:, 6 * (1 + nb):6 * (1 + nb) + npheno]
        cam_raw = raw[:, -3:]
        cam = torch.cat([cam_raw[:, :1].clamp(-10.0, 10.0).exp(), cam_raw[:, 1:]], dim=1)
        return {
            "root_6d": root_6d,
            "bones_6d": bones_6d,
            "phenotypes": torch.sigmoid(pheno_raw),
            "cam": cam,
            "root_R": rotation_6d_to_matrix(root_6d),
            "bones_R": rotation_6d_to_matrix(bones_6d),
        }
