"""reports/<profile>/train_rl.md: the learned baselines' learning curves (return, SR, H-Coll against env steps)
and their training settings (stage 05)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.report.eval import COLOURS, LABELS
from socialwm.report.figures import md_table, plt, save_figure

CURVES = (("return", "episode return (the row's own reward)"), ("SR", "SR (training episodes)"),
          ("H-Coll", "H-Coll (training episodes)"))
FIGURE = "train_rl_curves.png"


def smooth(values: list, k: int) -> np.ndarray:
    """Trailing mean over the last k updates that finished an episode (NaN where none did yet)."""
    v = np.array([np.nan if x is None else x for x in values], np.float64)
    out = np.full_like(v, np.nan)
    for i in range(len(v)):
        w = v[max(0, i - k + 1): i + 1]
        w = w[np.isfinite(w)]
        if w.size:
            out[i] = w.mean()
    return out


def curves_figure(histories: dict[str, list[dict]], path: Path, dpi: int = 90) -> str:
    pyplot = plt()
    fig, axes = pyplot.subplots(1, len(CURVES), figsize=(4.2 * len(CURVES), 3.2))
    for row, hist in histories.items():
        if not hist:
            continue
        steps = np.array([h["env_steps"] for h in hist])
        k = max(1, len(hist) // 20)
        for ax, (key, _) in zip(axes, CURVES):
            ax.plot(steps, smooth([h[key] for h in hist], k), color=COLOURS.get(row), label=LABELS.get(row, row))
    for ax, (key, title) in zip(axes, CURVES):
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("env steps")
        if key != "return":
            ax.set_ylim(-0.02, 1.02)
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi)


def load_histories(root: Path, rows) -> dict[str, list[dict]]:
    """{row: history} of the rows stage 05 trained (artifacts/<p>/train_rl/<row>/history.json)."""
    out = {}
    for row in rows:
        path = Path(root) / "train_rl" / row / "history.json"
        if path.is_file():
            out[row] = io.read_json(path, "learning curve", "train_rl")
    return out


def write_report(report_dir: Path, profile: str, summaries: dict[str, dict], histories: dict[str, list[dict]],
                 settings: dict, dpi: int = 90) -> list[str]:
    """train_rl.md and its figure; returns the files written (relative to report_dir)."""
    fig = curves_figure(histories, Path(report_dir) / "figures" / FIGURE, dpi)
    rows = [[LABELS.get(r, r), f"{s['env_steps']:,}", f"{s['train_s']:.0f}", "yes" if s["truncated"] else "no",
             "-" if s["final_SR"] is None else f"{100 * s['final_SR']:.1f}",
             "-" if s["final_H-Coll"] is None else f"{100 * s['final_H-Coll']:.1f}", f"{s['parameters']:,}"]
            for r, s in summaries.items()]
    lines = [f"# Learned baselines: training (stage 05, profile `{profile}`)", "",
             "PPO point-nav (Habitat-official's reward), Falcon (its reward and auxiliary tasks) and NavThinker "
             "(Falcon plus a latent dynamics model) trained with one PPO on the home family's training scenes "
             "(docs/method.md, \"Learned baselines\"). Rates: the training episodes of the last tenth of the updates "
             "(sampled actions, their own scenes); the test-split numbers are in the evaluation's tables.", "",
             md_table(["row", "env steps", "wall s", "time-capped", "SR % (train)", "H-Coll % (train)",
                       "policy parameters"], rows), "",
             md_table(["setting", "value"], [[k, v] for k, v in settings.items()]), "",
             f"![learning curves](figures/{fig})", ""]
    io.write_text(Path(report_dir) / "train_rl.md", "\n".join(lines))
    return ["train_rl.md", f"figures/{fig}"]


# ------------------------------------------------------------------------------------------------
# the README's part (stage 09)
# ------------------------------------------------------------------------------------------------
PAPER_ROW = {"ppo_pointnav": "Habitat-official", "falcon": "Falcon", "navthinker": "NavThinker"}
DIFFERS = {
    "ppo_pointnav": "Habitat-official's point-nav reward (-delta geodesic, -0.01 a step, +2.5 on success) and PPO "
                    "settings, trained from scratch on our simulator; a depth row and a frame stack instead of the "
                    "256 x 256 depth image, the ResNet and the LSTM.",
    "falcon": "Falcon's reward and its three auxiliary heads (human count, positions, next path points; "
              "privileged, training only, each weighed 0.1 without Falcon's standardisation), on the same "
              "reduced network; trained from scratch, not fine-tuned from a PointNav policy.",
    "navthinker": "Falcon plus a small recurrent latent dynamics model (GRU + Gaussian latent, not Dreamer's "
                  "discrete one) trained online from a replay buffer; at test time it sees only depth, goal and "
                  "previous action, where the released configuration also feeds true human states.",
}


def paired_difference(dir_a: Path, dir_b: Path, key: str = "collision", resamples: int = 2000,
                      seed: int = 0) -> dict | None:
    """Mean of a's minus b's per-episode `key` over the episodes both played, with a 95% paired bootstrap
    interval (the same fixed episodes, resampled together); None when either run is missing."""
    import pandas as pd

    pa, pb = Path(dir_a) / "episodes.csv", Path(dir_b) / "episodes.csv"
    if not (pa.is_file() and pb.is_file()):
        return None
    a, b = pd.read_csv(pa), pd.read_csv(pb)
    j = a[["episode_id", key]].merge(b[["episode_id", key]], on="episode_id", suffixes=("_a", "_b"))
    if j.empty:
        return None
    d = j[f"{key}_a"].to_numpy(np.float64) - j[f"{key}_b"].to_numpy(np.float64)
    rng = np.random.default_rng(seed)
    boots = d[rng.integers(0, len(d), size=(resamples, len(d)))].mean(axis=1)
    lo, hi = np.percentile(boots, [2.5, 97.5])
    return {"diff": float(d.mean()), "ci95": [float(lo), float(hi)], "episodes": int(len(d))}


def _verdict(pd_: dict, lower: str, higher: str) -> str:
    lo, hi = pd_["ci95"]
    return lower if hi < 0 else higher if lo > 0 else "not distinguishable from"


def claim_lines(eval_root: Path, metrics: dict[str, dict]) -> list[str]:
    """The paper's main claim on our runs (home, final_position): Social-WM's H-Coll against each learned row,
    and Falcon's auxiliary tasks against plain PPO, as paired differences with 95% intervals."""
    from socialwm.report.eval import rate_cell

    lines = []
    learned = [m for m in PAPER_ROW if m in metrics]
    if "social_wm" in metrics and learned:
        for m in learned:
            pd_ = paired_difference(eval_root / "social_wm", eval_root / m)
            if pd_ is None:
                continue
            lines.append(f"- Social-WM's H-Coll ({rate_cell(metrics['social_wm'], 'H-Coll')} %) is "
                         f"**{_verdict(pd_, 'below', 'above')}** {LABELS[m]}'s ({rate_cell(metrics[m], 'H-Coll')} %): "
                         f"paired difference {100 * pd_['diff']:+.1f} points [{100 * pd_['ci95'][0]:+.1f}, "
                         f"{100 * pd_['ci95'][1]:+.1f}] over {pd_['episodes']} episodes.")
    if "falcon" in metrics and "ppo_pointnav" in metrics:
        pd_ = paired_difference(eval_root / "falcon", eval_root / "ppo_pointnav")
        if pd_ is not None:
            v = _verdict(pd_, "lower", "raise")
            text = "leave H-Coll not distinguishable from" if v.startswith("not") else f"**{v}** H-Coll against"
            lines.append(f"- Falcon's reward and auxiliary tasks {text} plain PPO's: "
                         f"{rate_cell(metrics['falcon'], 'H-Coll')} % vs "
                         f"{rate_cell(metrics['ppo_pointnav'], 'H-Coll')} %, paired difference "
                         f"{100 * pd_['diff']:+.1f} points [{100 * pd_['ci95'][0]:+.1f}, {100 * pd_['ci95'][1]:+.1f}].")
    return lines


def readme_lines(root: Path, report_dir: Path, metrics: dict[str, dict]) -> list[str]:
    """The README's section on the learned baselines: how they differ, the claims, the learning curves."""
    rows = [m for m in PAPER_ROW if m in metrics]
    if not rows:
        return ["Not evaluated: `eval.methods` names none of ppo_pointnav, falcon, navthinker.", ""]
    summary = Path(root) / "train_rl" / "summary.json"
    trained = io.read_json(summary, "train_rl summary", "train_rl")["rows"] if summary.is_file() else {}
    lines = ["Our learned baselines are reductions of the released methods, trained by stage 05 on our simulator "
             "for a budget of CPU minutes (the released runs: about 15M steps on 4 GPUs over 2 days); each "
             "evaluated row sees its depth row, the point goal and its previous action only.", ""]
    for m in rows:
        t = trained.get(m)
        budget = (f" Trained {t['env_steps']:,} env steps in {t['train_s'] / 60:.1f} min"
                  + (" (time-capped)." if t["truncated"] else ".")) if t else ""
        lines.append(f"- **{LABELS[m]}** (paper row: {PAPER_ROW[m]}): {DIFFERS[m]}{budget}")
    lines += [""] + claim_lines(Path(root) / "eval" / "final_position", metrics) + [""]
    if (Path(report_dir) / "figures" / FIGURE).is_file():
        lines += ["Learning curves (training episodes, trailing means; [train_rl.md](train_rl.md)):", "",
                  f"![learned baselines' learning curves](figures/{FIGURE})", ""]
    return lines
