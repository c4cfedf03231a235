"""score's report.md: the paper's Tables 1 and 2 in markdown, from the summaries of
evaluation/summary.py."""

from __future__ import annotations

from hoi_pipeline.evaluation.behave_protocol import ALIGNMENTS
from hoi_pipeline.evaluation.chamfer import NORMALISED_FSCORES
from hoi_pipeline.evaluation.summary import fscore_key


def format_mean_std(s: dict) -> str:
    """"mean ± std" of a summary.mean_std result with one decimal, "-" without values."""
    return "-" if s.get("mean") is None else f"{s['mean']:.1f} ± {s['std']:.1f}"


def report_markdown(title: str, box_mode: str, methods: dict[str, dict], human: dict | None = None) -> str:
    """Tables in the layout of the paper's Tables 1 and 2: object Chamfer (cm) per method, then
    by visibility, then by category. ``methods`` maps a name to a summary.summarise result."""
    lines = [f"# {title}", "", f"Box mode: **{box_mode}**. Object Chamfer in cm (mean ± std over frames; "
             "lower is better), after aligning the reconstructed body to the GT body (BEHAVE protocol).", ""]
    lines += ["| method | object Chamfer | > 30% visible | < 30% visible | failed |", "|---|---|---|---|---|"]
    for name, s in methods.items():
        ge = "-" if s["vis_ge_30"] is None else f"{s['vis_ge_30']:.1f}"
        lt = "-" if s["vis_lt_30"] is None else f"{s['vis_lt_30']:.1f}"
        lines.append(f"| {name} | {format_mean_std(s)} | {ge} | {lt} | {s['failed']} |")
    if human is not None:
        lines += ["", f"Human Chamfer (cm): {format_mean_std(human)}"]
    categories = sorted({c for s in methods.values() for c in s["by_category"]})
    lines += ["", "| category | " + " | ".join(methods) + " |", "|---|" + "---|" * len(methods)]
    for c in categories:
        cells = [format_mean_std(s["by_category"].get(c, {})) for s in methods.values()]
        lines.append(f"| {c} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def score_report(summary: dict, threshold_m: float) -> str:
    """score's report.md of its summary (summary.score_summary): Table 1 and Table 2 layouts,
    F-scores at ``threshold_m`` metres, the per-category table, the oracle, the human Chamfer,
    the body alignment and the failed frames."""
    fkey = fscore_key(threshold_m)
    mode = summary["box_mode"]
    pretty = {"gt": "GT", "predicted": "Predicted"}[mode]
    mean = summary["baselines"]["category_mean"]
    # on BEHAVE the one training shape of each category is its GT template: the baseline is an oracle
    mean_name = "GT template (oracle)" if mean.get("is_gt_template") else "category mean shape"
    methods = {"ours (shape prior)": summary["object"], mean_name: mean, "3D box": summary["baselines"]["box"]}
    md = report_markdown(f"Reconstruction on the {summary['split']} split ({summary['n']} frames)", pretty,
                         {k: v["chamfer_cm"] for k, v in methods.items()}, summary["human"]["chamfer_cm"])
    if summary.get("protocol") == "chore":
        main, apart = summary["object"]["chamfer_cm"]["vis_ge_30_stats"], summary["object"]["chamfer_cm"]["vis_lt_30_stats"]
        md += (f"\n**CHORE protocol**: object Chamfer {format_mean_std(main)} cm over the {main['n']} frames >= 30 % "
               f"visible (the main number); the {apart['n']} frames < 30 % visible, reported apart: "
               f"{format_mean_std(apart)} cm.\n")
    normalised = [k for k in NORMALISED_FSCORES if k in summary["object"]]
    lines = ["", "## Table 1 layout", "", "| Methods | Object Chamfer ↓ (cm) | F-score @ "
             f"{threshold_m * 100:.0f} cm ↑ |" + "".join(f" F-score @ {NORMALISED_FSCORES[k]:.0%} ↑ |" for k in normalised),
             "|---|---|---|" + "---|" * len(normalised)]

    def number(f):
        return "-" if f is None else f"{f:.3f}"

    for name, s in methods.items():
        lines.append(f"| {name} | {format_mean_std(s['chamfer_cm'])} | {number(s.get(fkey))} |"
                     + "".join(f" {number(s.get(k))} |" for k in normalised))
    if normalised:
        lines += ["", "F-score @ 1 / 2 / 5 %: normalised as HDM and ProciGen report it (distances in units of twice "
                      "the GT object's radius about its centroid, strictly below the threshold); @ 5 cm in metres "
                      "as CHORE reports it."]
    lines += ["", "## Table 2 layout", "", "| B-Box Mode | Visibility | " + " | ".join(methods) + " |",
              "|---|---|" + "---|" * len(methods)]
    frames = summary.get("frames_by_visibility", {})
    for label, key, bin_key in (("All", None, "all"), ("≥ 30%", "vis_ge_30_stats", "vis_ge_30"),
                                ("< 30%", "vis_lt_30_stats", "vis_lt_30")):
        n_bin = frames.get(bin_key)
        cells = []
        for s in methods.values():
            stats = s["chamfer_cm"] if key is None else s["chamfer_cm"][key]
            # a method that failed on some of the bin's frames averages fewer: say over how many
            scored = f" (n = {stats['n']})" if n_bin is not None and 0 < stats["n"] < n_bin else ""
            cells.append(format_mean_std(stats) + scored)
        count = "" if n_bin is None else f" ({n_bin} frames)"
        lines.append(f"| {pretty} | {label}{count} | " + " | ".join(cells) + " |")
    other = "predicted" if mode == "gt" else "gt"
    command = summary.get("other_box_mode_command") or f"hoi run score --set decode.box_mode={other}"
    lines += ["", f"The other box mode: `{command}` (cached beside this one)."]
    if "oracle_chamfer_cm" in summary["object"]:
        lines += ["", f"Best of {summary['samples']} samples (oracle): "
                      f"{format_mean_std(summary['object']['oracle_chamfer_cm'])} cm."]
    h = summary["human"]["chamfer_cm"]
    alignment = ALIGNMENTS[summary.get("body_alignment", "vertex")]
    lines += ["", "Human Chamfer (human's aligned body vs GT body, after the alignment): "
                  f"{format_mean_std(h)} cm.",
              "", f"Body alignment: {alignment}."]
    if summary.get("failed_frames"):
        lines += ["", f"Failed frames: {summary['failed_frames']} (see results.json `errors`)."]
    return md + "\n".join(lines) + "\n"
