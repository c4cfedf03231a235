"""Single-stage 3D box detector for one human and one object per image: nn.Modules only.

A small ResNet-style CNN written by hand (no torchvision, no pretrained weights), a light
feature-pyramid neck that brings the stride-16 and stride-32 features to the output stride,
a global context vector (average of the deepest features) added everywhere, and SMOKE-style
dense heads (one human and one object per image, so no RoIs and no NMS): a centre heatmap per
class and, at every cell, the regression the box would have if its centre were there.

Shapes (B batch, H x W network input, h x w = H / stride x W / stride output grid, C = 20
object categories):

    x          (B, 5, H, W)  float: RGB in [0, 1] minus 0.5, then the per-pixel camera-ray
                             channels (u - cx) / fx and (v - cy) / fy of the network input
                             (geometry/camera.pixel_rays), so the network sees the intrinsics
    heatmap    (B, 2, h, w)  logits of the projected 3D centre; channel 0 human, 1 object. The
                             stage reads them as a spatial softmax per channel (one instance)
    human      (B, 12, h, w) regression of a human box centred at each cell, layout HUMAN_SLICES
    object     (B, 9 + 3 C, h, w)  the same for the object; dims per category, layout
                             OBJECT_SLICES
    category   (B, C, h, w)  object category logits at each cell

Regression layout per cell (hoi_pipeline/detection/boxes3d.py decodes it):

    offset  2   projected centre in output cells relative to the cell: u = stride (i + du) +
                (stride - 1) / 2 (pixel convention of geometry/camera.py)
    depth   1   log(virtual depth) minus the prior ``log_depth_mean`` (geometry/boxes.py:
                z_metric = z_virtual * f_net / 512)
    rot6d   6   allocentric rotation, 6D: the box's z (up) axis then its x axis, each a 3-vector
                (Gram-Schmidt as in geometry/rotation.py, z kept exactly); turned egocentric
                through the centre ray by the decoder. The output bias starts at "z up in the
                image (camera -y), x along camera x", the typical upright box
    dims    3 (human) or 3 C (object, per category): log(dims / class mean dims)

Nothing here reads files or keeps state beyond parameters and the constant priors (class mean
dims, depth prior) that the constructor is given, so a checkpoint's config rebuilds the model.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

N_CATEGORIES = 20
IN_CHANNELS = 5
HUMAN_SLICES = {"offset": slice(0, 2), "depth": slice(2, 3), "rot6d": slice(3, 9), "dims": slice(9, 12)}
HUMAN_CHANNELS = 12
UPRIGHT_6D = (0.0, -1.0, 0.0, 1.0, 0.0, 0.0)
"""rot6d of an upright box facing the camera: z axis = camera -y (up in the image), x = camera x."""


def object_slices(n_categories: int = N_CATEGORIES) -> dict[str, slice]:
    """Channel layout of the object regression map for ``n_categories`` categories."""
    return {"offset": slice(0, 2), "depth": slice(2, 3), "rot6d": slice(3, 9), "dims": slice(9, 9 + 3 * n_categories)}


OBJECT_SLICES = object_slices()


def _bn(c: int) -> nn.BatchNorm2d:
    return nn.BatchNorm2d(c)


class BasicBlock(nn.Module):
    """ResNet basic block: two 3x3 convolutions with BatchNorm, identity or 1x1 projection.

    (B, c_in, H, W) -> (B, c_out, H / stride, W / stride).
    """

    def __init__(self, c_in: int, c_out: int, stride: int = 1):
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride, 1, bias=False)
        self.bn1 = _bn(c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, 1, 1, bias=False)
        self.bn2 = _bn(c_out)
        self.skip = None
        if stride != 1 or c_in != c_out:
            self.skip = nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride, bias=False), _bn(c_out))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = F.relu(self.bn1(self.conv1(x)), inplace=True)
        y = self.bn2(self.conv2(y))
        return F.relu(y + (x if self.skip is None else self.skip(x)), inplace=True)


class Backbone(nn.Module):
    """Stem then four stages of basic blocks, each starting at stride 2.

    Stem: a 3x3 stride-2 convolution (stem_stride 2), or a 5x5 stride-2 then a 3x3 stride-2
    convolution (stem_stride 4: cheap at high input resolution). (B, 5, H, W) -> features at
    strides 2, 4, 8, 16 times stem_stride with ``widths`` channels (sizes rounded up where H or
    W is not a multiple of the stride).
    """

    def __init__(self, stem: int, widths: tuple[int, ...], blocks: tuple[int, ...], stem_stride: int = 2):
        super().__init__()
        if len(widths) != 4 or len(blocks) != 4:
            raise ValueError(f"backbone needs 4 stage widths and block counts, got {widths}, {blocks}")
        if stem_stride == 2:
            layers = [nn.Conv2d(IN_CHANNELS, stem, 3, 2, 1, bias=False), _bn(stem), nn.ReLU(inplace=True)]
        elif stem_stride == 4:
            layers = [nn.Conv2d(IN_CHANNELS, stem, 5, 2, 2, bias=False), _bn(stem), nn.ReLU(inplace=True),
                      nn.Conv2d(stem, stem, 3, 2, 1, bias=False), _bn(stem), nn.ReLU(inplace=True)]
        else:
            raise ValueError(f"stem_stride must be 2 or 4, not {stem_stride}")
        self.stem = nn.Sequential(*layers)
        stages, c = [], stem
        for w, n in zip(widths, blocks):
            layers = [BasicBlock(c, w, 2)] + [BasicBlock(w, w) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            c = w
        self.stages = nn.ModuleList(stages)

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        x = self.stem(x)
        feats = []
        for stage in self.stages:
            x = stage(x)
            feats.append(x)
        return feats


class Head(nn.Module):
    """3x3 conv + ReLU + 1x1 conv: (B, c, h, w) -> (B, out, h, w).

    With ``own_conv=False`` the 1x1 conv alone: the 3x3 conv + ReLU is the Detector's shared
    ``head_trunk``.
    """

    def __init__(self, c: int, out: int, bias: float = 0.0, own_conv: bool = True):
        super().__init__()
        self.conv = nn.Conv2d(c, c, 3, 1, 1) if own_conv else None
        self.out = nn.Conv2d(c, out, 1)
        nn.init.normal_(self.out.weight, std=1e-3)
        nn.init.constant_(self.out.bias, bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.out(x if self.conv is None else F.relu(self.conv(x), inplace=True))


class Detector(nn.Module):
    """Human and object 3D boxes from an image and its intrinsics (shapes: module docstring).

    Args:
        input_size: (W, H) network input in pixels, multiples of ``out_stride``.
        stem: channels of the stem.
        stem_stride: 2 or 4, the stem's stride (4 for high input resolutions).
        widths: channels of the four stages (strides 4, 8, 16, 32).
        blocks: basic blocks per stage.
        out_stride: stride of the output grid: 2 or 4 times stem_stride (4 or 8 with the
            default stem).
        head_width: channels of the neck and the heads.
        shared_head: one 3x3 conv + ReLU shared by the four heads, each then its own 1x1 conv
            (the four 3x3 convs are about half the network's FLOPs at the small profile's size).
        n_categories: object categories C.
        human_mean_dims: (3,) mean human box dims in metres (training split).
        object_mean_dims: (C, 3) mean object box dims per category in metres (training split).
        log_depth_mean: prior of log(virtual depth), added to the depth channel.
    """

    def __init__(
        self,
        input_size: tuple[int, int] = (160, 120),
        stem: int = 16,
        stem_stride: int = 2,
        widths: tuple[int, ...] = (24, 48, 96, 160),
        blocks: tuple[int, ...] = (1, 1, 1, 1),
        out_stride: int = 8,
        head_width: int = 64,
        shared_head: bool = False,
        n_categories: int = N_CATEGORIES,
        human_mean_dims: tuple[float, ...] = (0.6, 0.5, 1.6),
        object_mean_dims: tuple[tuple[float, ...], ...] | None = None,
        log_depth_mean: float = 3.0,
    ):
        super().__init__()
        w, h = (int(s) for s in input_size)
        if out_stride not in (2 * stem_stride, 4 * stem_stride):
            raise ValueError(f"out_stride must be {2 * stem_stride} or {4 * stem_stride} with stem_stride {stem_stride}, "
                             f"not {out_stride}")
        if w % out_stride or h % out_stride:
            raise ValueError(f"input_size {input_size}: width and height must be multiples of out_stride {out_stride}")
        self.input_size = (w, h)
        self.out_stride = out_stride
        self.n_categories = n_categories
        self.log_depth_mean = float(log_depth_mean)
        widths, blocks = tuple(widths), tuple(blocks)
        self.backbone = Backbone(stem, widths, blocks, stem_stride)
        self._first = 0 if out_stride == 2 * stem_stride else 1  # first backbone stage the neck reads
        self.lateral = nn.ModuleList([nn.Conv2d(c, head_width, 1) for c in widths[self._first:]])
        self.smooth = nn.Sequential(nn.Conv2d(head_width + 2, head_width, 3, 1, 1, bias=False), _bn(head_width),
                                    nn.ReLU(inplace=True))
        self.context = nn.Linear(widths[-1], head_width)
        self.head_trunk = None
        if shared_head:
            self.head_trunk = nn.Sequential(nn.Conv2d(head_width, head_width, 3, 1, 1), nn.ReLU(inplace=True))
        own = not shared_head
        self.heatmap = Head(head_width, 2, bias=0.0, own_conv=own)
        self.human = Head(head_width, HUMAN_CHANNELS, own_conv=own)
        self.object = Head(head_width, 9 + 3 * n_categories, own_conv=own)
        self.category = Head(head_width, n_categories, own_conv=own)
        with torch.no_grad():
            for head in (self.human, self.object):
                head.out.bias[3:9] = torch.tensor(UPRIGHT_6D)
        if object_mean_dims is None:
            object_mean_dims = ((0.4, 0.4, 0.4),) * n_categories
        omd = torch.as_tensor(object_mean_dims, dtype=torch.float32)
        if omd.shape != (n_categories, 3):
            raise ValueError(f"object_mean_dims must be ({n_categories}, 3), got {tuple(omd.shape)}")
        self.register_buffer("human_mean_dims", torch.as_tensor(human_mean_dims, dtype=torch.float32).reshape(3))
        self.register_buffer("object_mean_dims", omd)

    @property
    def grid_size(self) -> tuple[int, int]:
        """(w, h) of the output grid."""
        return self.input_size[0] // self.out_stride, self.input_size[1] // self.out_stride

    def forward(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """x (B, 5, H, W) -> {'heatmap', 'human', 'object', 'category'} maps (module docstring)."""
        if x.shape[1] != IN_CHANNELS or (x.shape[3], x.shape[2]) != self.input_size:
            raise ValueError(f"detector input must be (B, {IN_CHANNELS}, {self.input_size[1]}, {self.input_size[0]}), "
                             f"got {tuple(x.shape)}")
        feats = self.backbone(x)[self._first:]
        top = self.lateral[0](feats[0])
        size = top.shape[-2:]
        for lat, f in zip(self.lateral[1:], feats[1:]):
            top = top + F.interpolate(lat(f), size=size, mode="bilinear", align_corners=False)
        context = self.context(feats[-1].mean((2, 3)))[:, :, None, None]
        rays = F.avg_pool2d(x[:, 3:5], self.out_stride)
        y = self.smooth(torch.cat([F.relu(top + context), rays], 1))
        if self.head_trunk is not None:
            y = self.head_trunk(y)
        return {"heatmap": self.heatmap(y), "human": self.human(y), "object": self.object(y),
                "category": self.category(y)}
