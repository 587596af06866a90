"""reports/<profile>/cvae.md: the CVAE proposer's training curves, held-out numbers and sampled chunks."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.kinematics import integrate_chunk
from socialwm.report.figures import md_table, plt, save_figure

CURVES = (("l1", "reconstruction L1 per element (normalised)"), ("kl", "KL(q || p) [nats / chunk]"),
          ("loss", "loss = sum L1 + beta KL"))


def loss_curves(history: list[dict], path: Path) -> str:
    pyplot = plt()
    fig, axes = pyplot.subplots(1, len(CURVES), figsize=(4 * len(CURVES), 3.2))
    ep = np.array([h["epoch"] for h in history])
    for ax, (key, title) in zip(axes, CURVES):
        ax.plot(ep, [h["train"][key] for h in history], "-o", ms=3, color="tab:blue", label="train")
        ax.plot(ep, [h["val"][key] for h in history], "--o", ms=3, color="tab:red", label="val")
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("epoch")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def past_path(a_hist: np.ndarray) -> np.ndarray:
    """The executed history (T-1, 3) (NaN rows = before the episode start) as xy points (n+1, 2)
    ending at the origin facing +x: where the robot came from, in its current frame."""
    a = a_hist[~np.isnan(a_hist).any(-1)]
    poses = integrate_chunk(a[None])[0].numpy() if len(a) else np.zeros((1, 3))
    x, y, th = poses[-1]
    c, s = np.cos(-th), np.sin(-th)
    rel = poses[:, :2] - (x, y)
    return np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], axis=1)


def samples_figure(examples: dict, robot_radius_m: float, path: Path) -> str:
    """One panel per held-out context: the K sampled chunks and the recorded one, integrated into xy
    trajectories in the robot frame (x forward, y left, robot at the origin)."""
    pyplot = plt()
    n = len(examples["chunk"])
    cols = min(3, n)
    rows = int(np.ceil(n / cols))
    fig, axes = pyplot.subplots(rows, cols, figsize=(3.6 * cols, 3.4 * rows), squeeze=False)
    samples = integrate_chunk(examples["samples"]).numpy()        # (n, K, H+1, 3)
    nominal = integrate_chunk(examples["chunk"]).numpy()          # (n, H+1, 3)
    realized = integrate_chunk(examples["realized"]).numpy()
    for i, ax in enumerate(axes.ravel()):
        if i >= n:
            ax.axis("off")
            continue
        for k in range(samples.shape[1]):
            ax.plot(samples[i, k, :, 0], samples[i, k, :, 1], "-", color="tab:blue", alpha=0.6, lw=1.2,
                    marker=".", ms=3, label="CVAE samples" if k == 0 else None)
        ax.plot(nominal[i, :, 0], nominal[i, :, 1], "-", color="k", lw=2, marker="o", ms=3, label="recorded (nominal)")
        if examples["blocked"][i].any():
            ax.plot(realized[i, :, 0], realized[i, :, 1], "--", color="tab:red", lw=1.5, label="realized (gate cut)")
        past = past_path(examples["a_hist"][i])
        if len(past) > 1:
            ax.plot(past[:, 0], past[:, 1], ":", color="gray", lw=1.5, marker=".", ms=3, label="past actions")
        ax.add_patch(pyplot.Circle((0, 0), robot_radius_m, color="gray", alpha=0.12, lw=0))
        ax.annotate("", xy=(0.6 * robot_radius_m, 0), xytext=(0, 0), arrowprops={"arrowstyle": "->", "color": "gray"})
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.set_title(f"val context {i + 1} ({len(past) - 1} past actions)", fontsize=8)
        ax.set_xlabel("x forward [m]", fontsize=8)
        ax.set_ylabel("y left [m]", fontsize=8)
    axes[0, 0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return save_figure(fig, path)


def _f(x, digits=3):
    return "n/a" if x is None else f"{x:.{digits}f}"


def write_report(report_dir, profile: str, history: list[dict], evaluation: dict, examples: dict,
                 settings: dict, robot_radius_m: float = 0.25) -> Path:
    """evaluation / examples: `socialwm.cvae.train.evaluate`'s outputs; settings: model / data facts."""
    report_dir = Path(report_dir)
    fig_dir = report_dir / "figures"
    curves = loss_curves(history, fig_dir / "cvae_loss_curves.png")
    figure = samples_figure(examples, robot_radius_m, fig_dir / "cvae_samples.png")
    e, k = evaluation, evaluation["k"]
    recon, rep = e["recon_l1_physical"], e["repeat_last_l1_physical"]
    axes = md_table(["axis", "CVAE reconstruction L1", "repeat-last-action L1"],
                    [["fwd [m]", _f(recon["fwd_m"], 4), _f(rep["fwd_m"], 4)],
                     ["lat [m]", _f(recon["lat_m"], 4), _f(rep["lat_m"], 4)],
                     ["yaw [rad]", _f(recon["yaw_rad"], 4), _f(rep["yaw_rad"], 4)]])
    numbers = md_table(["metric", "value", "what it is"], [
        ["KL(q ‖ p) [nats / chunk]", _f(e["kl"]), f"{e['active_latent_dims']} latent dims carry > 0.01 nats"],
        [f"diversity: pairwise L2 of the {k} samples", _f(e["diversity_pairwise_l2"]),
         "mean over the K(K-1)/2 pairs of ‖a_i - a_j‖₂ over the H x 3 chunk, normalised units"],
        ["sample L1 to the recorded chunk", _f(e["sample_l1"]), "per element, mean over the K samples, normalised"],
        [f"best-of-{k} L1", _f(e["best_of_k_l1"]), "per element, the closest of the K samples, normalised"],
        ["mode (zero-noise) L1", _f(e["mode_l1"]), "per element, D(0, c) vs the recorded chunk, normalised"],
        [f"minADE_{k} [m]", _f(e["min_ade_m"]), "xy trajectories integrated in the robot frame"],
        [f"minFDE_{k} [m]", _f(e["min_fde_m"]), "end point of the closest sample"],
        ["end-point spread [m]", _f(e["endpoint_spread_m"]), "mean pairwise distance between the K end points"],
    ])
    text = [
        f"# CVAE trajectory proposer (profile `{profile}`)", "",
        "Stage 04 (`train_cvae`): a conditional VAE over H-step action chunks (fwd, lat, yaw), conditioned on the "
        "current latent z_t of the frozen `social_wm` world model's projector and the T-1 previous nominal actions "
        "(zero-padded and flagged before the episode start), goal-independent; trained with the L1 reconstruction "
        "plus beta-weighted KL of eq. cvae in the world model's normalised action units (each axis's bounds mapped "
        "to [-1, 1]). At planning time K candidates are decoded from the prior N(0, I) in one batch.", "",
        f"## Held-out numbers ({e['n_contexts']} val contexts of held-out scenes, K = {k})", "",
        "Reconstruction = decode of the posterior mean of each recorded chunk, mean absolute error per step and axis "
        "(physical units); the baseline repeats the last executed action for H steps.", "",
        axes, "", numbers, "",
        f"![sampled chunks]({Path('figures') / figure})", "",
        f"Each panel: the {k} sampled chunks (blue) of one held-out context and the recorded nominal chunk (black), "
        "integrated kinematically from the robot's pose (x forward, y left); grey dotted: the past actions the CVAE "
        "was conditioned on, leading to the current pose; red dashed: the realized motion where the collection gate "
        "cut a translation.", "",
        "## Training", "", f"![loss curves]({Path('figures') / curves})", "",
        md_table(["", "value"], [[key, v] for key, v in settings.items()]), "",
        "## How our setting differs from the paper's", "",
        "- The paper conditions G_theta on the latents of the last T frames; we use the current frame's latent plus "
        "the T-1 previous actions (the history's motion is in the actions; fewer inputs).",
        "- The behaviour data are our simulator's scripted collection intents (proceed, turn, wait, bypass, toward a "
        "pedestrian), not Habitat trajectories; the CVAE learns their distribution, nothing goal-directed.",
        "- The paper gives neither beta, the latent size nor the architecture (only ~5M parameters); ours are in "
        "params.yaml (`cvae`, `train_cvae`), the `paper` profile sized near 5M.",
        "- Scale: the default profile trains for minutes on CPU with the default world model's T and H; the `paper` "
        "profile uses T = 8, H = 8, K = 8.", ""]
    path = report_dir / "cvae.md"
    io.write_text(path, "\n".join(text))
    return path
