"""Posed Anny bodies of known joints, built straight from the model (not through the code under
test), for the tests that need a real body mesh: the registration and the BEHAVE fixture."""

import numpy as np
import torch

from hoi_pipeline.geometry.rotation import axis_angle_to_matrix
from hoi_pipeline.human.anny_body import MAIN_BONES, get_body


def posed_anny(bones: dict, phenotypes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Anny posed by axis-angle rotations of some MAIN_BONES (the others at rest), in Anny's world.

    Args:
        bones: {bone name: (3,) axis-angle, radians}. phenotypes: (6,) Anny's phenotype values.

    Returns:
        vertices (13718, 3) and joints (len(MAIN_BONES), 3) float64 metres, faces (F, 3) int64.
    """
    body = get_body()
    p = body.identity_params()
    aa = np.zeros((len(MAIN_BONES), 3))
    for name, v in bones.items():
        aa[MAIN_BONES.index(name)] = v
    p.bone_rotations = torch.as_tensor(axis_angle_to_matrix(aa), dtype=torch.float32)[None]
    p.phenotypes = torch.tensor([list(phenotypes)], dtype=torch.float32)
    with torch.no_grad():
        out = body(p)
    return (out.vertices[0].numpy().astype(np.float64), out.joints[0].numpy().astype(np.float64),
            body.faces.numpy().astype(np.int64))
