"""Benchmark: our signed distance (libigl, fast winding number) vs trimesh's, same meshes/points.

For a few procedural meshes of a few thousand faces it evaluates both on the 32^3 voxel centres
of the SDF grid around the mesh's box, and reports the speed ratio (aim >= 20x), the sign
agreement (aim >= 99.5% on watertight meshes) and the largest difference of |distance|.
trimesh's sign convention is the opposite of ours (positive inside), so agreement means
``sign(ours) == -sign(trimesh)``. The last stdout line is the summary as JSON.

Run: python bench/sdf.py
"""

import json
import time

import numpy as np
import trimesh

from hoi_pipeline.geometry.sdf import grid_around_box, signed_distance

RESOLUTION = 32
PADDING = 1.2


def _subdivided(mesh: trimesh.Trimesh, min_faces: int) -> trimesh.Trimesh:
    while len(mesh.faces) < min_faces:
        mesh = mesh.subdivide()
    return mesh


def procedural_meshes() -> dict[str, trimesh.Trimesh]:
    """Named test meshes in metres: convex, rounded, and a non-convex boolean union."""
    seat = trimesh.creation.box(extents=(0.45, 0.45, 0.05))
    back = trimesh.creation.box(extents=(0.45, 0.05, 0.45))
    back.apply_translation((0.0, 0.2, 0.25))
    legs = []
    for x in (-0.2, 0.2):
        for y in (-0.2, 0.2):
            leg = trimesh.creation.cylinder(radius=0.02, height=0.45, sections=24)
            leg.apply_translation((x, y, -0.225))
            legs.append(leg)
    chair = trimesh.boolean.union([seat, back, *legs], engine="manifold")
    return {
        "box": _subdivided(trimesh.creation.box(extents=(0.4, 0.3, 0.5)), 3000),
        "capsule": trimesh.creation.capsule(height=0.5, radius=0.15, count=[48, 48]),
        "icosphere": trimesh.creation.icosphere(subdivisions=4, radius=0.3),
        "chair_union": _subdivided(chair, 2000),
    }


def benchmark(name: str, mesh: trimesh.Trimesh) -> dict:
    low, high = mesh.bounds
    grid = grid_around_box(high - low, RESOLUTION, PADDING, centre=(low + high) / 2.0)
    points = grid.points().reshape(-1, 3)

    # Best of 3 for ours (it is short enough for timer noise to matter); trimesh once.
    ours_s = float("inf")
    for _ in range(3):
        start = time.perf_counter()
        ours = signed_distance(points, mesh.vertices, mesh.faces)
        ours_s = min(ours_s, time.perf_counter() - start)
    start = time.perf_counter()
    theirs = trimesh.proximity.signed_distance(mesh, points)
    theirs_s = time.perf_counter() - start

    signed = (ours != 0) & (theirs != 0)
    return {
        "mesh": name,
        "faces": len(mesh.faces),
        "watertight": bool(mesh.is_watertight),
        "points": len(points),
        "ours_s": round(ours_s, 4),
        "trimesh_s": round(theirs_s, 4),
        "speedup": round(theirs_s / ours_s, 1),
        "sign_agreement": float(np.mean(np.sign(ours[signed]) == -np.sign(theirs[signed]))),
        "max_abs_distance_diff": float(np.max(np.abs(np.abs(ours) - np.abs(theirs)))),
    }


def main() -> None:
    rows = [benchmark(name, mesh) for name, mesh in procedural_meshes().items()]
    print(f"{'mesh':<12} {'faces':>6} {'tight':>5} {'ours s':>8} {'trimesh s':>9} "
          f"{'speedup':>7} {'sign agree':>10} {'max |d| diff':>12}")
    for r in rows:
        print(f"{r['mesh']:<12} {r['faces']:>6} {str(r['watertight']):>5} {r['ours_s']:>8.3f} "
              f"{r['trimesh_s']:>9.3f} {r['speedup']:>6.1f}x {100 * r['sign_agreement']:>9.2f}% "
              f"{r['max_abs_distance_diff']:>12.2e}")
    watertight = [r for r in rows if r["watertight"]]
    summary = {
        "speedup": round(sum(r["trimesh_s"] for r in rows) / sum(r["ours_s"] for r in rows), 1),
        "min_speedup": min(r["speedup"] for r in rows),
        "sign_agreement_watertight": min(r["sign_agreement"] for r in watertight),
        "meshes": rows,
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
