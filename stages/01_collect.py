"""Stage 01: collect offline episodes under the keep-out gate.

Reads:  params.yaml sections `sim`, `collect`.
Writes: artifacts/<profile>/collect/{shards/*.npz, shards.json, stats.json, calibration.json}
        reports/<profile>/collect.md (+ figures).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402
from socialwm.collect import collect, summarise  # noqa: E402
from socialwm.report.collect import write_collect_report  # noqa: E402

with pipeline.stage("collect") as run:
    sim_cfg, cfg = run.params["sim"], run.params["collect"]
    entries = collect(sim_cfg, cfg, run.out_dir)
    io.write_json(run.out_dir / "shards.json", {"shards": entries})
    stats = summarise(entries)

    calibration = None
    if cfg.calibration_episodes > 0:
        from socialwm.calibration import calibrate

        run.log.info("calibrating difficulty on %d evaluation episodes", cfg.calibration_episodes)
        calibration = calibrate(sim_cfg, cfg.calibration_episodes, seed=cfg.seed)
        io.write_json(run.out_dir / "calibration.json", calibration)
        stats["calibration"] = {k: calibration[k] for k in ("route_follower_hcoll", "stand_still_hcoll")}

    io.write_json(run.out_dir / "stats.json", stats)
    write_collect_report(stats, entries, run.out_dir, run.report_dir, calibration, run.profile)
    run.summary(episodes=stats["episodes"], transitions=stats["transitions"],
                blocked_fraction=round(stats["blocked_fraction"], 4))
