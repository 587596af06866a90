"""reports/<profile>/ablations.md: stage 08's four ablation tables (paper Tables "goal settings",
"planners", "realizable-action learning", "latent representation") and ours (admission, yield), drawn by the
same table code as the README (`socialwm.report.readme`): ours with 95% intervals, the paper's numbers right of `‖`.
"""
from __future__ import annotations

from pathlib import Path

from socialwm import io
from socialwm.report.readme import (
    admission_table,
    goal_table,
    latent_table,
    load_ablations,
    planners_table,
    read_optional,
    realizable_table,
    yield_table,
)


def write_ablations_report(report_dir, artifacts_root, differences: list[str]) -> Path:
    root = Path(artifacts_root)
    abl = load_ablations(root)
    diagnostic = read_optional(root / "train_wm" / "diagnostic.json") or {}
    lines = ["# Ablations (stage 08)", "",
             "Numbers measured by this run, 95% bootstrap intervals in brackets (rates in %). Right of `‖`: the "
             "paper's published numbers (Habitat, Social-HM3D), for reference only: a different simulator, "
             "encoder and scale.", "",
             "## Goal settings (paper Table \"goal settings\")", "", *goal_table(root, abl["goals"]),
             "## Trajectory planners (paper Table \"planners\")", "", *planners_table(root, abl["planners"]),
             "## Realizable-action learning (paper Table \"realizable-action learning\")", "",
             *realizable_table(root, abl["realizable_id"], diagnostic),
             "## Latent representation (paper Table \"latent representation\")", "", *latent_table(root, abl["latent"]),
             "## Admissibility rule and fallback (ours, no paper table)", "", *admission_table(root, abl["admission"]),
             "## How Social-WM+ yields (ours, no paper table)", "", *yield_table(root, abl["yield"])]
    if differences:
        lines += ["## How this setting differs from the paper's", ""] + [f"- {d}" for d in differences] + [""]
    path = Path(report_dir) / "ablations.md"
    io.write_text(path, "\n".join(lines))
    return path
