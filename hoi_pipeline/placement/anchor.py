"""The body-anchored object box: detect's object centre moved into the reconstructed body's depth.

Why. The detector's depth of the object relative to the human in the same image is better than
either absolute depth, and score aligns the reconstructed body to the GT body (and the object
with it), so the object box is placed in the body's scale: scaled about the camera by the ratio
of the body's depth to detect's human-box depth (docs/reconstruction.md, "Predicted boxes").
"""

from __future__ import annotations

import numpy as np

from hoi_pipeline.geometry.boxes import box_from_points


def anchor_to_body(object_centre, human_box_centre, human_box_R, body_vertices, shift: float = 0.0):
    """detect's object box centres moved into the reconstructed body's depth (decode.anchor=human).

    Each centre is scaled about the camera by z_body / z_human_box, z_body the depth of the centre
    of the box of orientation human_box_R around the body's vertices (the detector's human-box
    definition): the object's depth relative to the human, which the detector reads better than
    either absolute depth, is kept. With ``shift`` s > 0 the centre also moves by s times the gap
    left between that body-box centre and the scaled human-box centre (both at depth z_body, so
    the gap is sideways and vertical): the object then follows the body where the two estimates
    of the person's position disagree, as it does in depth.

    Args:
        object_centre: (N, 3) detect's object box centres, camera frame, m.
        human_box_centre: (N, 3) detect's human box centres, camera frame, m (z > 0).
        human_box_R: (N, 3, 3) detect's human box rotations, box -> camera.
        body_vertices: (N, V, 3) the aligned body's vertices, camera frame, m.
        shift: s in [0, 1].

    Returns:
        (anchored centres (N, 3) float64, the depth ratios z_body / z_human_box (N,) float64).
    """
    human_box_centre = np.asarray(human_box_centre, np.float64)
    if len(body_vertices) != len(human_box_centre):
        raise ValueError(f"anchor_to_body: {len(human_box_centre)} human boxes, {len(body_vertices)} bodies")
    body_centre, _ = box_from_points(np.asarray(body_vertices, np.float64), np.asarray(human_box_R, np.float64))
    scale = body_centre[:, 2] / human_box_centre[:, 2]
    gap = body_centre - human_box_centre * scale[:, None]
    return np.asarray(object_centre, np.float64) * scale[:, None] + shift * gap, scale
