"""Stage 09: the report, reports/<profile>/README.md (docs/artifacts.md), and its figures and videos.

Reads:  params.yaml sections `sim`, `planner`, `eval`, `report`; artifacts/<profile>/collect/stats.json
        (+ the val shards), encode_cache/manifest.json (+ the val cache), train_wm/diagnostic.json,
        train_wm/social_wm/model.pt, train_cvae/summary.json, eval/<goal>/social_wm/* for the four goal settings,
        eval/final_position/<method>/*, eval_transfer/final_position/<method>/metrics.json, reports/<profile>/run.json;
        optional: ablations/<name>.json (stage 08), eval/planner_calibration.json, reports/<profile>/bench_planner.json.
Writes: reports/<profile>/README.md, figures/report_*.png, videos/*.gif; artifacts/<profile>/report/summary.json.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402
from socialwm.report.readme import build_report  # noqa: E402


def main():
    with pipeline.stage("report") as run:
        summary = build_report(run.artifacts_root, run.report_dir, run.params["sim"], run.params["eval"],
                               run.params["report"], run.profile, run.log, planner_cfg=run.params["planner"])
        io.write_json(run.out_dir / "summary.json", summary)
        run.summary(files=len(summary["files"]), seconds=summary["seconds"],
                    ablations=sum(summary["ablations"].values()))


if __name__ == "__main__":
    main()
