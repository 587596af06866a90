"""reports/<profile>/collect.md: what stage 01 collected, and how hard the episodes are."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.report.figures import md_table, plt, save_figure, save_image
from socialwm.report.paper import paper_numbers

_DATA, _MAIN = paper_numbers()["data"], paper_numbers()["main_results"]
PAPER = dict(episodes=_DATA["train_episodes"], transitions=_DATA["transitions"],
             blocked_fraction=round(_DATA["blocked_fraction_pct"] / 100, 4), scenes=_DATA["train_scenes"],
             astar_hcoll=round(_MAIN["social_hm3d"]["astar"][_MAIN["columns"].index("H-Coll")] / 100, 4))


def _scene_walls(scene_id: str) -> np.ndarray:
    from socialwm.sim.scene import scene_from_id

    return scene_from_id(scene_id).walls


def plot_episode_topdown(ep: dict, path: Path, title: str) -> str:
    """Top-down view of one collected episode: walls, robot path (blocked steps marked), humans."""
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(6, 6))
    for (x0, y0), (x1, y1) in _scene_walls(ep["scene"]):
        ax.plot([x0, x1], [y0, y1], color="0.2", lw=1.5)
    humans = ep["humans"]
    for i in range(humans.shape[1]):
        ax.plot(humans[:, i, 0], humans[:, i, 1], color="tab:orange", lw=1, alpha=0.8,
                label="human paths" if i == 0 else None)
        ax.add_patch(pyplot.Circle(humans[-1, i], 0.3, color="tab:orange", alpha=0.5))
    robot = ep["robot"]
    ax.plot(robot[:, 0], robot[:, 1], color="tab:blue", lw=2, label="robot path")
    b = np.flatnonzero(ep["blocked"])
    ax.scatter(robot[b, 0], robot[b, 1], s=18, color="tab:red", zorder=3, label="gate blocked")
    ax.scatter(*robot[0, :2], marker="o", s=60, color="tab:blue", zorder=4, label="start")
    ax.scatter(*ep["goal"], marker="*", s=180, color="tab:green", zorder=4, label="goal")
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="best")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    return save_figure(fig, path)


def write_collect_report(stats: dict, entries: list[dict], collect_dir: Path, report_dir: Path,
                         calibration: dict | None, profile: str) -> Path:
    from socialwm.collect import load_episode

    fig_dir = report_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)

    # episode-length histogram
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(6, 3))
    for split in ("train", "val"):
        lengths = [n for e in entries if e["split"] == split for n in e["n_steps"]]
        if lengths:
            ax.hist(lengths, bins=30, alpha=0.6, label=f"{split} ({len(lengths)} episodes)")
    ax.set_xlabel("episode length [steps]")
    ax.set_ylabel("episodes")
    ax.legend()
    hist_png = save_figure(fig, fig_dir / "collect_episode_lengths.png")

    # sample episode: the one of the first shard with the most gate-blocked steps
    first = entries[0]
    with np.load(collect_dir / first["file"]) as z:
        starts, blocked = z["ep_frame_start"], z["blocked"]
        per_ep = [int(blocked[a:b].sum()) for a, b in zip(starts[:-1], starts[1:])]
    e_idx = int(np.argmax(per_ep))
    ep = load_episode(collect_dir / first["file"], e_idx)
    picks = np.linspace(0, len(ep["frames"]) - 1, num=min(8, len(ep["frames"]))).round().astype(int)
    strip = np.concatenate([np.pad(ep["frames"][i], ((2, 2), (2, 2), (0, 0)), constant_values=255) for i in picks],
                           axis=1)
    strip_png = save_image(strip, fig_dir / "collect_frames.png")
    top_png = plot_episode_topdown(
        ep, fig_dir / "collect_topdown.png",
        f"{ep['scene']}: {len(ep['nominal'])} steps, {int(ep['blocked'].sum())} blocked, "
        f"{ep['humans'].shape[1]} humans")

    rows = [["episodes", stats["episodes"], PAPER["episodes"]],
            ["transitions", stats["transitions"], PAPER["transitions"]],
            ["blocked fraction", round(stats["blocked_fraction"], 4), PAPER["blocked_fraction"]],
            ["scenes (train + val)", stats["scenes"], f"{PAPER['scenes']} (train)"]]
    split_rows = [[k, v["episodes"], v["transitions"], round(v["blocked_fraction"], 4), v["scenes"]]
                  for k, v in stats["splits"].items()]
    lines = [
        f"# Data collection (profile `{profile}`)", "",
        "Behaviour policy: noisy route following with intent chunks (proceed, turn, wait, bypass, "
        "head toward a pedestrian) under the keep-out gate. Our simulator is a 2D pymunk crowd "
        "world with ray-cast egocentric RGB, not Habitat / Social-HM3D; the paper's figures are "
        "shown as reference only.", "",
        md_table(["", "ours", "paper (Habitat, Social-HM3D)"], rows), "",
        md_table(["split", "episodes", "transitions", "blocked fraction", "scenes"], split_rows), "",
    ]
    if calibration:
        lines += [
            "## Difficulty calibration", "",
            f"Evaluation mode (no gate), `{calibration['family']}` family, `{calibration['split']}` split, "
            f"{calibration['episodes']} episodes: how often does a robot collide with a human?", "",
            md_table(["controller", "human-collision rate", "95% CI", "paper"], [
                ["route follower (A*, ignores humans)", calibration["route_follower_hcoll"],
                 _ci(calibration.get("route_follower_ci95")), PAPER["astar_hcoll"]],
                ["standing still", calibration["stand_still_hcoll"], _ci(calibration.get("stand_still_ci95")), "-"],
            ]), "",
        ]
        clearance = calibration.get("robot_clearance_m", 0.0)
        lines += [(f"Pedestrians stop {clearance:g} m from the robot's centre (`sim.humans.robot_clearance_m`), so a "
                   "robot that stands still is never hit: every collision in evaluation is one the robot's own move "
                   "makes." if clearance > 0 else
                   "`sim.humans.robot_clearance_m` is 0: pedestrians may walk into a robot that stands still "
                   "(their ORCA leaves half of each avoidance to it)."), ""]
    lines += [
        "## Episode lengths", "", f"![episode lengths](figures/{hist_png})", "",
        "## Sample egocentric frames", "", f"The episode below (`{ep['scene']}`), evenly spaced frames:", "",
        f"![frames](figures/{strip_png})", "",
        "## One episode from above", "", f"![top-down](figures/{top_png})", "",
    ]
    path = report_dir / "collect.md"
    io.write_text(path, "\n".join(lines))
    return path


def _ci(ci) -> str:
    return "-" if not ci else f"[{ci[0]:.3f}, {ci[1]:.3f}]"
