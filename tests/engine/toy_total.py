"""Engine-test stage: sums the upstream values; also reads an optional external file."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hoi_pipeline.engine.params import param
from tests.engine.toy_stages import _count

VERSION = 1
FORMATS = ("txt", "csv")  # `hoi export total DEST --format F`


@dataclass(frozen=True)
class Params:
    offset: float = 0.0
    extra: str = param("", path=True, help="optional external file whose content enters the key")


def run(ctx, p: Params) -> dict:
    _count("total.runs")
    values = np.asarray(ctx.input("double")["values"][:])
    total = float(values.sum() + p.offset)
    ctx.output_path("total.txt").write_text(f"{total}\n")
    extra = Path(p.extra) if p.extra else None
    return {"total": total, "extra": extra.read_text() if extra and extra.is_file() else None}


def export(folder, fmt: str, dest, params: Params) -> int:
    """`hoi export total DEST --format F`: total.txt copied to DEST/total.F."""
    import shutil

    shutil.copyfile(Path(folder) / "total.txt", Path(dest) / f"total.{fmt}")
    return 1


def inspect_png(folder, sample: int, png, params: Params, split=None) -> None:
    """`hoi inspect total --png FILE`: a grey square."""
    from hoi_pipeline.viz import drawing

    drawing.save_png(png, np.full((8, 8, 3), 128, np.uint8))
