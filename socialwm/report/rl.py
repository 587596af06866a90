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
