"""reports/<profile>/wm.md: world-model training curves and the residual diagnostic (paper Table "residual")."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.metrics import roc_curve
from socialwm.report.figures import md_table, plt, save_figure
from socialwm.report.paper import paper_numbers

# paper Table "residual" (Social-HM3D, DINOv2-small, 22,512 transitions of 584 held-out episodes)
_RES = paper_numbers()["residual"]
PAPER = {**{name: dict(zip(("blocked", "free", "auroc"), _RES[name])) for name in ("all", "easy", "hard")},
         "id_mae_free": _RES["id_mae_free"], "blocked_fraction": _RES["blocked_fraction"]}
CURVES = (("tf", "one-step (teacher-forced)"), ("ol", "open-loop H steps"), ("sig", "SIGReg"), ("id", "ID NLL"))


def loss_curves(histories: dict[str, list[dict]], path: Path) -> str:
    pyplot = plt()
    fig, axes = pyplot.subplots(1, len(CURVES), figsize=(4 * len(CURVES), 3.2))
    colours = {"pretrain": "tab:gray", "latent_wm": "tab:blue", "social_wm": "tab:red"}
    for ax, (key, title) in zip(axes, CURVES):
        offset = 0
        for phase, hist in histories.items():
            rows = [h for h in hist if "train" in h]
            if not rows:
                continue
            ep = offset + np.array([h["epoch"] for h in rows])
            c = colours.get(phase, None)
            if key in rows[0]["train"]:
                ax.plot(ep, [h["train"][key] for h in rows], "-", color=c, label=f"{phase} train")
                ax.plot(ep, [h["val"][key] for h in rows], "--", color=c, label=f"{phase} val")
            if key in ("tf", "ol") and f"{key}_copy" in rows[0]["val"]:
                ax.plot(ep, [h["val"][f"{key}_copy"] for h in rows], ":", color="k", lw=1,
                        label="copy-last (val)" if phase == "pretrain" or offset == 0 else None)
            if phase == "pretrain":
                offset = int(ep[-1])
        ax.set_title(title)
        ax.set_xlabel("epoch")
        if key in ("tf", "ol", "sig"):
            ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def roc_figure(arrays: dict[str, dict], path: Path) -> str:
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(4.5, 4.2))
    for variant, arr in arrays.items():
        style = "-" if variant == "social_wm" else "--"
        for name, mask, colour in (("all", None, "k"), ("easy", arr["easy"], "tab:green"),
                                   ("hard", arr["hard"], "tab:red")):
            s, y = (arr["resid"], arr["blocked"]) if mask is None else (arr["resid"][mask], arr["blocked"][mask])
            if y.any() and (~y).any():
                fpr, tpr = roc_curve(s, y)
                ax.plot(fpr, tpr, style, color=colour, label=f"{variant} {name}")
        if arr["img_blocked"].any() and (~arr["img_blocked"]).any():
            fpr, tpr = roc_curve(arr["img_resid"], arr["img_blocked"])
            ax.plot(fpr, tpr, style, color="tab:purple", label=f"{variant} imagined")
    ax.plot([0, 1], [0, 1], ":", color="gray", lw=1)
    ax.set_xlabel("false positive rate (free flagged)")
    ax.set_ylabel("true positive rate (blocked flagged)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path)


def histogram_figure(arr: dict, path: Path) -> str:
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 2, figsize=(9, 3.2))
    for ax, (s, y, title) in zip(axes, ((arr["resid"], arr["blocked"], "observed transitions"),
                                        (arr["img_resid"], arr["img_blocked"], "imagined transitions (rollouts)"))):
        if len(s):
            bins = np.linspace(0, max(float(np.quantile(s, 0.995)), 1e-3), 40)
            ax.hist(s[~y], bins=bins, alpha=0.6, density=True, label=f"free ({int((~y).sum())})")
            ax.hist(s[y], bins=bins, alpha=0.6, density=True, label=f"blocked ({int(y.sum())})")
        ax.set_title(title)
        ax.set_xlabel("residual ||a - I(z_t, z_t+1 - z_t)||_xy (normalised units)")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _f(x, digits=3):
    return "n/a" if x is None else f"{x:.{digits}f}"


def _action_use_lines(p: dict) -> list[str]:
    """How much the imagination depends on the action chunk it is given."""
    if p.get("action_use_h_step") is None:
        return []
    return [f"Action use: the same contexts rolled out with another rollout's action chunk give an H-step error of "
            f"{p['other_chunk_h_step']:.4f}, {_f(p['action_use_h_step'])}x the error with their own chunk (1.0 = "
            "the imagination ignores the chunk the planner scores; the image goals' cost compares candidates by "
            "their imagined latents alone, docs/metrics.md).", ""]


_GROUP_NAMES = {"in_view": "in view", "beside": "beside", "behind": "behind"}


def _pedestrian_cell(ped: dict | None) -> str:
    if not ped:
        return "-"
    return " / ".join(_f(ped["groups"][g]["auroc_near"]) for g in _GROUP_NAMES if g in ped["groups"])


def _pedestrian_lines(main: str, ped: dict | None) -> list[str]:
    """The pedestrian probe's section (socialwm.wm.pedestrians), or nothing when it did not run."""
    if not ped:
        return []
    rows = [[_GROUP_NAMES.get(g, g), ", ".join(f"{b:+.0f}" for b in v["sectors_deg"]), _f(v["near_rate"]),
             _f(v["auroc_near"]), _f(v["mae_near_m"], 2)] for g, v in ped["groups"].items()]
    return [f"## What the latents hold of pedestrians (`{main}`, a probe; no planner reads it)", "",
            f"A probe on the planner's latents of the last {ped['history']} frames and the actions between them "
            f"regresses, per {360 // ped['sectors']}-degree bearing sector around the robot (0 = ahead, + = left), "
            f"the distance to the nearest pedestrian (clipped at {ped['max_m']} m; the simulator's positions are "
            f"its labels); fit on {ped['train_frames']} train-split frames ({ped['epochs']} epochs), scored on "
            f"{ped['val_frames']} val-split frames. AUROC: a pedestrian within {ped['near_m']} m against minus the "
            "predicted distance, per sector, averaged over the row's sectors; MAE where one is within 1.5 m. "
            "The camera sees only the sectors in view: beside and behind can only come from the history "
            "(socialwm/wm/pedestrians.py).", "",
            md_table(["sectors", "centres [deg]", f"share with a pedestrian within {ped['near_m']} m",
                      "AUROC", "MAE [m]"], rows), ""]


def write_report(report_dir, profile: str, histories: dict, diagnostics: dict, arrays: dict, settings: dict) -> Path:
    """diagnostics / arrays: {variant: run_diagnostic output}; settings: model / data facts for the notes."""
    report_dir = Path(report_dir)
    fig_dir = report_dir / "figures"
    curves = loss_curves(histories, fig_dir / "wm_loss_curves.png")
    roc = roc_figure(arrays, fig_dir / "wm_roc.png")
    main = "social_wm" if "social_wm" in diagnostics else next(iter(diagnostics))
    hist = histogram_figure(arrays[main], fig_dir / "wm_residual_hist.png")
    d = diagnostics[main]
    rows = []
    for name in ("all", "easy", "hard"):
        sub = ({"blocked": d["resid_blocked_mean"], "free": d["resid_free_mean"]} if name == "all"
               else d["subset_resid_mean"][name])
        rows.append([name.capitalize(), _f(d["blocked_fraction"][name]), _f(sub["blocked"], 2), _f(sub["free"], 2),
                     _f(d["auroc"][name]), f"{PAPER['blocked_fraction'][name]:.3f}", f"{PAPER[name]['blocked']:.2f}",
                     f"{PAPER[name]['free']:.2f}", f"{PAPER[name]['auroc']:.3f}"])
    table = md_table(["Subset", "blocked frac.", "Blocked resid.", "Free resid.", "AUROC", "paper: blocked frac.",
                      "paper: Blocked resid.", "paper: Free resid.", "paper: AUROC"], rows)
    p = d["prediction_mse"]
    variants = md_table(
        ["variant", "AUROC all", "AUROC easy", "AUROC hard", "ID MAE free", "imagined AUROC (all H steps)",
         "imagined AUROC (step 1)", "1-step MSE / copy-last", "H-step MSE / copy-last", "action use (H steps)",
         "pedestrian probe AUROC in view / beside / behind"],
        [[v, _f(x["auroc"]["all"]), _f(x["auroc"]["easy"]), _f(x["auroc"]["hard"]), _f(x["id_mae_free"]),
          _f(x["imagined"]["auroc_all_steps"]), _f(x["imagined"]["auroc_first_step"]),
          f"{x['prediction_mse']['one_step']:.4f} / {x['prediction_mse']['copy_last_one_step']:.4f}",
          f"{x['prediction_mse']['h_step']:.4f} / {x['prediction_mse']['copy_last_h_step']:.4f}",
          _f(x["prediction_mse"].get("action_use_h_step")), _pedestrian_cell(x.get("pedestrians"))]
         for v, x in diagnostics.items()])
    text = [
        f"# Latent world model and the realizable-action residual (profile `{profile}`)", "",
        "Stage 03 (`train_wm`): a projector over the frozen encoder tokens, a transformer predictor "
        "conditioned on nominal actions (AdaLN-zero), trained with one-step teacher-forced, H-step open-loop "
        "and SIGReg losses (shared pretrained trunk), then each variant with a fresh realizable inverse-dynamics "
        "head at 10x the trunk's learning rate (`social_wm`: its Gaussian NLL reaches the trunk, eq. 6; "
        "`latent_wm`: the trunk never sees it, its ID head is a stop-gradient probe).", "",
        f"## Residual diagnostic (`{main}`, paper Table \"residual\")", "",
        f"{d['n_transitions']} observed transitions of {d['n_episodes']} held-out episodes (held-out scenes). "
        f"Residual = ||a - I(z_t, z_t+1 - z_t)||_xy in normalised action units. Easy / Hard: {d['subsets']}.", "",
        table, "",
        f"ID-model MAE on free transitions: **{_f(d['id_mae_free'])}** (normalised units, mean over fwd/lat/yaw; "
        f"paper: {PAPER['id_mae_free']:.2f}); per axis in physical units: "
        + ", ".join(f"{k} {_f(v, 4)}" for k, v in d["id_mae_free_per_axis_physical"].items()) + ".", "",
        f"Imagined transitions (world-model rollouts of the nominal actions, what the planner scores): AUROC "
        f"**{_f(d['imagined']['auroc_all_steps'])}** over all H steps, "
        f"{_f(d['imagined']['auroc_first_step'])} at the first step; per step: "
        + ", ".join(_f(a) for a in d["imagined"]["auroc_per_step"]) + f" ({d['imagined']['how']}).", "",
        f"Latent prediction error (mean squared error per latent dimension): one step {p['one_step']:.4f} vs "
        f"copy-last {p['copy_last_one_step']:.4f} (ratio {_f(p['ratio_one_step'])}); H={p['horizon']} steps "
        f"{p['h_step']:.4f} vs copy-last {p['copy_last_h_step']:.4f} (ratio {_f(p['ratio_h_step'])}).", "",
        *_action_use_lines(p),
        f"![ROC curves]({Path('figures') / roc})", "", f"![residual histograms]({Path('figures') / hist})", "",
        "## Variants (realizable-action ablation, transition level)", "", variants, "",
        *_pedestrian_lines(main, d.get("pedestrians")),
        "## Training", "", f"![loss curves]({Path('figures') / curves})", "",
        md_table(["", "value"], [[k, v] for k, v in settings.items()]), "",
        "## How our setting differs from the paper's", "",
        "- Simulator: our 2D crowd simulator with a rendered egocentric RGB view, not Habitat / Social-HM3D; "
        "the keep-out gate is the same idea (cut translations that would enter a pedestrian's keep-out).",
        "- Encoder: the frozen encoder named in the encode-cache manifest (default EfficientNet-Lite0, ImageNet "
        "weights from PyPI), not DINOv2-small; its tokens are pooled to M and projected to D by our projector.",
        "- Scale: far fewer episodes and a smaller predictor on the default profile (CPU budget); the `paper` "
        "profile restores M=16, D=384, 6 layers, T=8, H=8.",
        "- Residual units: normalised action units (each axis's bounds mapped to [-1, 1]); the paper does not state "
        "its units, so absolute residual values are comparable only loosely; AUROC is unit-free.",
        "- Easy / Hard subsets: defined here by pedestrian-proximity terciles of episodes (the paper does not "
        "define them); their blocked fractions are reported beside the paper's.", ""]
    path = report_dir / "wm.md"
    io.write_text(path, "\n".join(text))
    return path
