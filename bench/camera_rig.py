"""Benchmark: the detector trained and tested on orbit cameras against a fixed camera rig. One run.

A monocular detector reads the scene's depth from the metric sizes it has learnt: a scene scaled
about the camera renders the same image (bench/detect_errors.py, table 2). With orbit cameras
(the dataset's default) that is all it has. A fixed rig (`dataset.cameras=rig`: the same height,
distance and pitch in every frame, docs/stages.md) adds the floor as a metric cue, as one capture
studio does. Both datasets hold the same scenes (people, poses, objects, where they stand); only
the cameras differ. For each kind the bench brings the profile's dataset, train_detector and
detect up to date through the Runner with the same ``--set`` overrides, so the two detectors
train on the same schedule, and reports detect's test-split summary side by side.

The detector alone is compared: ``detect.category_fusion=0`` is always set (the category head
would need its own training on each kind of camera), and ``train_detector.extra_frames=false``
unless ``--set`` says otherwise; ``detector_frames.cameras`` follows the dataset's, so that with
extra frames each detector trains on its own kind of camera only (unused, it leaves the key alone).

Run: python bench/camera_rig.py --profile small --set train_detector.epochs=16 [--set ...]
(the default profile, tiny, trains on 20 frames: it checks the bench runs, its numbers mean nothing)
(a fresh small cache generates the rig's 6,500 frames, about 20 minutes, and trains two detectors)
The last stdout line is the summary as JSON.
"""

import json

from _profile import artifact_folders, profile_parser

KINDS = ("orbit", "rig")
COLUMNS = (  # (label, summary path)
    ("object iou_mean", ("object", "iou_mean")),
    ("object iou >= 0.25", ("object", "iou_ge_025")),
    ("object iou >= 0.5", ("object", "iou_ge_050")),
    ("object centre cm", ("object", "center_err_cm_median")),
    ("object depth cm", ("object", "depth_err_cm_median")),
    ("object rot deg", ("object", "rot_err_deg_median")),
    ("human iou_mean", ("human", "iou_mean")),
    ("human centre cm", ("human", "center_err_cm_median")),
    ("human depth cm", ("human", "depth_err_cm_median")),
    ("category accuracy", ("category_accuracy",)),
)


def detect_summary(profile: str, kind: str, sets: list[str]) -> dict:
    """detect's manifest summary (test split) with the dataset's cameras set to ``kind``."""
    folder = artifact_folders(profile, ["detect"], [*sets, f"dataset.cameras={kind}",
                                                    f"detector_frames.cameras={kind}"])["detect"]
    return json.loads((folder / "manifest.json").read_text())["summary"]


def lookup(summary: dict, path: tuple[str, ...]):
    for key in path:
        summary = summary[key]
    return summary


def main() -> None:
    ap = profile_parser(__doc__, None)  # detect's summary covers the whole test split
    # tiny by default (seconds; `make bench` runs every bench with its defaults): the machinery, not
    # numbers. The demo profile installs the shipped detector instead of training one per camera kind.
    ap.set_defaults(profile="tiny")
    args = ap.parse_args()
    base = ["detect.category_fusion=0", "detect.split=test"]
    if not any(s.startswith("train_detector.extra_frames=") for s in args.sets):
        base.append("train_detector.extra_frames=false")
    sets = base + args.sets
    summaries = {kind: detect_summary(args.profile, kind, sets) for kind in KINDS}
    print(f"profile {args.profile}, --set {' '.join(sets)}; test split, {summaries['orbit']['n']} frames each\n")
    print("| cameras | " + " | ".join(label for label, _ in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for kind in KINDS:
        cells = [f"{lookup(summaries[kind], path):.3f}" if "iou" in label or "accuracy" in label
                 else f"{lookup(summaries[kind], path):.1f}" for label, path in COLUMNS]
        print(f"| {kind} | " + " | ".join(cells) + " |")
    by_category = {kind: summaries[kind]["object"]["by_category"] for kind in KINDS}
    print("\nobject iou_mean by category (orbit -> rig):")
    for name in by_category["orbit"]:
        print(f"  {name:18s} {by_category['orbit'][name]:.3f} -> {by_category['rig'][name]:.3f}")
    out = {kind: {label: lookup(summaries[kind], path) for label, path in COLUMNS} for kind in KINDS}
    print(json.dumps({"bench": "camera_rig", "profile": args.profile, "sets": sets, **out,
                      "by_category": by_category}))


if __name__ == "__main__":
    main()
