"""Stage 04: train the CVAE trajectory proposer on the frozen social_wm latents and evaluate it; then the
goal localiser's depth CNN (Social-WM+'s image goals, ours) on the collected frames.

Reads:  params.yaml sections `world_model` (T, H), `cvae`, `train_cvae` (and `sim.robot` for the
        action bounds), `localiser`, `train_localiser` (and `sim`, `collect.jpeg_quality`);
        artifacts/<profile>/train_wm/social_wm/model.pt (frozen world model),
        artifacts/<profile>/collect/ (nominal actions, frames), artifacts/<profile>/encode_cache/ (frozen tokens).
Writes: artifacts/<profile>/train_cvae/{model.pt, checkpoint.pt, history.json, summary.json},
        artifacts/<profile>/train_cvae/localiser/{model.pt, checkpoint.pt, history.json, summary.json},
        reports/<profile>/cvae.md (+ figures/cvae_*.png), reports/<profile>/localiser.md.
"""
import logging
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402
from socialwm.cvae.train import train_cvae  # noqa: E402
from socialwm.localiser.train import train_localiser  # noqa: E402
from socialwm.report.cvae import write_report  # noqa: E402
from socialwm.report.localiser import write_report as write_localiser_report  # noqa: E402

with pipeline.stage("train_cvae") as run:
    for name in ("socialwm.cvae", "socialwm.localiser"):  # the training loops' epoch lines go to the stage log
        train_log = logging.getLogger(name)
        train_log.setLevel(logging.INFO)
        train_log.handlers[:], train_log.propagate = run.log.handlers, False
    cvae_cfg, cfg, robot = run.params["cvae"], run.params["train_cvae"], run.params["sim"].robot
    bounds = (robot.action_low, robot.action_high)
    wm_path = run.artifact("train_wm", "social_wm", "model.pt")
    result = train_cvae(run.artifact("collect"), run.artifact("encode_cache"), wm_path, run.out_dir, cvae_cfg, cfg,
                        bounds)
    if not result["complete"]:
        raise ValueError("train_cvae: training did not finish; rerun to resume")
    ev, wm_cfg = result["evaluation"], run.params["world_model"]
    settings = {"model": f"latent {cvae_cfg.latent_dim}, {cvae_cfg.layers} x {cvae_cfg.hidden} MLPs, "
                         f"{result['parameters']:,} parameters",
                "condition": f"z_t ({wm_cfg.tokens} x {wm_cfg.dim}) + {wm_cfg.history_len - 1} past actions",
                "chunk": f"H = {wm_cfg.horizon_len} steps x (fwd, lat, yaw)",
                "contexts train / val": f"{result['n_train_contexts']} / {result['n_val_contexts']}",
                "epochs": f"{len(result['history'])} of {cfg.epochs}" + (" (truncated)" if result["truncated"] else ""),
                "windows per epoch": cfg.windows_per_epoch or "all",
                "batch / lr / beta": f"{cfg.batch_size} / {cfg.lr} / {cfg.beta} (warmup {cfg.beta_warmup_frac})",
                "training wall time [s]": result["train_s"], "machine": pipeline.machine_description()}
    write_report(run.report_dir, run.profile, result["history"], ev, result["examples"], settings, robot.radius_m)
    last = result["history"][-1]["val"] if result["history"] else {}
    summary = {**ev, "val_l1": last.get("l1"), "val_kl": last.get("kl"), "epochs": len(result["history"]),
               "truncated": result["truncated"], "parameters": result["parameters"],
               "n_train_contexts": result["n_train_contexts"], "n_val_contexts": result["n_val_contexts"],
               "history_len": wm_cfg.history_len, "horizon_len": wm_cfg.horizon_len, "train_s": result["train_s"],
               "world_model": str(wm_path)}
    io.write_json(run.out_dir / "summary.json", summary)
    loc_cfg, loc_train = run.params["localiser"], run.params["train_localiser"]
    loc = train_localiser(run.artifact("collect"), run.out_dir / "localiser", run.params["sim"], loc_cfg, loc_train,
                          run.params["collect"].jpeg_quality, loc_train.eval_spacing_m)
    if not loc["complete"]:
        raise ValueError("train_cvae: the goal localiser's training did not finish; rerun to resume")
    io.write_json(run.out_dir / "localiser" / "summary.json", {k: v for k, v in loc.items() if k != "history"})
    write_localiser_report(run.report_dir, run.profile, loc, loc_cfg, loc_train, pipeline.machine_description())
    run.summary(recon_l1_fwd_m=round(ev["recon_l1_physical"]["fwd_m"], 4), best_of_k_l1=round(ev["best_of_k_l1"], 4),
                diversity=round(ev["diversity_pairwise_l2"], 4), train_s=result["train_s"],
                localiser_final_within_0_2m=loc["routes"].get("final_within_0.2m"), localiser_s=loc["train_s"])
