"""Stage 03: train the safety-aware latent world model (+ ablation variant) and run the residual diagnostic.

Reads:  params.yaml sections `world_model`, `train_wm` (and `sim.robot` for the action bounds, `sim.camera` for
        the pedestrian probe's field of view);
        artifacts/<profile>/collect/ (labels), artifacts/<profile>/encode_cache/ (frozen tokens).
Writes: artifacts/<profile>/train_wm/{pretrain,<variant>}/{model.pt, checkpoint.pt, history.json},
        artifacts/<profile>/train_wm/diagnostic.json (social_wm; docs/artifacts.md),
        artifacts/<profile>/train_wm/<variant>/diagnostic.json, reports/<profile>/wm.md (+ figures).
Multi-GPU: `torchrun --nproc_per_node N stages/03_train_wm.py --profile P` (rank 0 writes).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import torch.distributed as dist  # noqa: E402

from socialwm import io, pipeline  # noqa: E402
from socialwm.device import resolve_device  # noqa: E402
from socialwm.report.wm import write_report  # noqa: E402
from socialwm.wm.data import open_split  # noqa: E402
from socialwm.wm.diagnostic import run_diagnostic  # noqa: E402
from socialwm.wm.model import load_world_model  # noqa: E402
from socialwm.wm.pedestrians import pedestrian_diagnostic  # noqa: E402
from socialwm.wm.train import train_world_models  # noqa: E402

with pipeline.stage("train_wm") as run:
    wm_cfg, cfg, robot = run.params["world_model"], run.params["train_wm"], run.params["sim"].robot
    collect_dir, cache_dir = run.artifact("collect"), run.artifact("encode_cache")
    results = train_world_models(collect_dir, cache_dir, run.out_dir, wm_cfg, cfg, robot.action_low, robot.action_high)
    if dist.is_initialized() and dist.get_rank() != 0:
        raise SystemExit(0)
    incomplete = [name for name, r in results.items() if not r["complete"]]
    if incomplete:
        raise ValueError(f"train_wm: phase(s) {', '.join(incomplete)} did not finish; rerun to resume")
    val_shards = open_split(collect_dir, cache_dir, "val", with_humans=True)
    device = resolve_device(cfg.device)
    diagnostics, arrays = {}, {}
    # the pedestrian probe: each variant's latents, the same probe and frames
    train_shards = open_split(collect_dir, cache_dir, "train", with_humans=True) if cfg.diag_pedestrian_epochs else None
    for variant in cfg.variants:
        model = load_world_model(run.out_dir / variant / "model.pt", map_location=device)
        diagnostics[variant], arrays[variant] = run_diagnostic(model, val_shards, cfg.diag_conflict_radius_m,
                                                               cfg.diag_max_episodes, device, n_boot=cfg.diag_bootstrap)
        run.log.info("%s: AUROC all %s, imagined %s, 1-step MSE ratio %s", variant,
                     diagnostics[variant]["auroc"]["all"], diagnostics[variant]["imagined"]["auroc_all_steps"],
                     diagnostics[variant]["prediction_mse"]["ratio_one_step"])
        if train_shards is not None:
            ped = diagnostics[variant]["pedestrians"] = pedestrian_diagnostic(
                model, train_shards, val_shards, run.params["sim"].camera.hfov_deg, cfg.diag_pedestrian_epochs,
                cfg.diag_pedestrian_frames, device=device)
            run.log.info("%s: pedestrian probe AUROC (within %.1f m) %s", variant, ped["near_m"],
                         {g: v["auroc_near"] for g, v in ped["groups"].items()})
        io.write_json(run.out_dir / variant / "diagnostic.json", diagnostics[variant])
    main = "social_wm" if "social_wm" in diagnostics else cfg.variants[0]
    summary = {**diagnostics[main], "variant": main,
               "variants": {v: {"auroc": d["auroc"], "imagined_auroc": d["imagined"]["auroc_all_steps"]}
                            for v, d in diagnostics.items()}}
    io.write_json(run.out_dir / "diagnostic.json", summary)
    histories = {name: r["history"] for name, r in results.items()}
    train_s = sum(h.get("seconds", 0) for r in results.values() for h in r["history"])
    settings = {"model": f"M={wm_cfg.tokens} tokens x D={wm_cfg.dim}, {wm_cfg.layers} layers, {wm_cfg.heads} heads, "
                         f"T={wm_cfg.history_len}, H={wm_cfg.horizon_len}, {wm_cfg.conditioning}",
                "epochs": f"{cfg.pretrain_epochs} pretrain + {cfg.joint_epochs} joint per variant",
                "windows per epoch": cfg.windows_per_epoch or "all",
                "batch / lr / id_lr_mult": f"{cfg.batch_size} / {cfg.lr} / {cfg.id_lr_mult}",
                "loss weights tf / ol / sig / id":
                    f"{cfg.lambda_tf} / {cfg.lambda_ol} / {cfg.lambda_sig} / {cfg.lambda_id}",
                "training wall time [s]": round(train_s, 1), "machine": pipeline.machine_description()}
    write_report(run.report_dir, run.profile, histories, diagnostics, arrays, settings)
    run.summary(auroc=summary["auroc"]["all"], imagined_auroc=summary["imagined"]["auroc_all_steps"],
                id_mae_free=summary["id_mae_free"], train_s=round(train_s, 1))
