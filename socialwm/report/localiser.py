"""reports/<profile>/localiser.md: the goal localiser's depth CNN (Social-WM+'s image goals, ours): its training
curve, the calibration on views without pedestrians and how well it places val-scene route nodes on the map."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.report.figures import md_table, plt, save_figure


def _curve(history: list[dict], path: Path) -> str:
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(4.5, 3.2))
    ep = np.array([h["epoch"] for h in history])
    ax.plot(ep, [h["train"]["loss"] for h in history], "-o", ms=3, color="tab:blue", label="train")
    ax.plot(ep, [h["val"]["loss"] for h in history], "--o", ms=3, color="tab:red", label="val")
    ax.set_xlabel("epoch")
    ax.set_title("L1 of log depth per ray", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def _f(v, fmt="{:.3f}"):
    return "-" if v is None or (isinstance(v, float) and not np.isfinite(v)) else fmt.format(v)


def write_report(report_dir, profile: str, result: dict, cfg, train_cfg, machine: str) -> Path:
    """result: `socialwm.localiser.train.train_localiser`'s summary (with its history)."""
    report_dir = Path(report_dir)
    curve = _curve(result["history"], report_dir / "figures" / "localiser_loss.png") if result["history"] else None
    cal, routes = result["calibration"], result["routes"]
    pct = lambda v: _f(None if v is None else 100 * v, "{:.0f}")
    text = [
        f"# Goal localiser (profile `{profile}`; Social-WM+'s image goals, ours)", "",
        "Stage 04 also trains a small CNN that reads the depth of each image column from an RGB view (walls and "
        "furniture stand floor to ceiling in our world, so a column's depth is how far the floor and ceiling reach "
        "into it), against the depth camera's row at the collected frames' poses. Social-WM+ uses it to place a "
        "goal image on the scene's walls-only map (docs/method.md, \"Image goals by localisation\"); the "
        "paper-faithful Social-WM row does not use it.", "",
        "## Calibration on views without pedestrians", "",
        f"{cal.get('views', 0)} val-scene views rendered at collected poses without pedestrians (as goal images are): "
        f"the predicted depth is scaled by {_f(cal.get('scale'))} (the median ratio of true to predicted depth); "
        f"median relative depth error {pct(cal.get('median_rel_error_before'))}% before, "
        f"{pct(cal.get('median_rel_error_after'))}% after, median absolute error "
        f"{_f(cal.get('median_abs_error_m'))} m.", "",
        "## Route nodes placed on the map", "",
        f"{routes.get('episodes', 0)} val-scene episodes: each route node's view (rendered as the memory's node "
        f"images are) is placed from its predicted depth, node by node from the start "
        f"(`socialwm.localiser.matcher.WallMatcher.localise_route`).", "",
        md_table(["", "median error [m]", "within 0.2 m %", "within 0.5 m %"], [
            [f"every node ({routes.get('nodes', 0)})", _f(routes.get("node_median_m")),
             pct(routes.get("node_within_0.2m")), pct(routes.get("node_within_0.5m"))],
            ["final node (the goal)", _f(routes.get("final_median_m")), pct(routes.get("final_within_0.2m")),
             pct(routes.get("final_within_0.5m"))]]) if routes.get("episodes") else "(not evaluated)", "",
        f"Placing one episode's nodes takes {_f(routes.get('seconds_per_episode'), '{:.2f}')} s (median).", "",
        "## Training", "",
        *([f"![loss]({Path('figures') / curve})", ""] if curve else []),
        md_table(["", "value"], [
            ["model", f"convs {list(cfg.channels)} (height stride 2), 2 column convs; {result['parameters']:,} "
                      f"parameters; input {cfg.input_height} x {cfg.rays}"],
            ["frames train / val", f"{result['train_frames']} / {result['val_frames']}"],
            ["epochs", f"{result['epochs']} of {train_cfg.epochs}" + (" (truncated)" if result["truncated"] else "")],
            ["val L1 of log depth", _f(result.get("val_log_depth_l1"), "{:.4f}")],
            ["training wall time [s]", result["train_s"]], ["machine", machine]]), "",
    ]
    path = report_dir / "localiser.md"
    io.write_text(path, "\n".join(text) + "\n")
    return path
