"""reports/<profile>/eval_<goal>.md (and eval_transfer.md): the closed-loop table and top-down episodes.

Everything here is read from the eval artifacts (metrics.json and the per-episode npz logs);
the paper's numbers come from `paper_numbers.yaml` and sit in their own column group.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.metrics import nearest_human_distance
from socialwm.report.figures import md_table, plt, save_figure
from socialwm.report.paper import paper_numbers

RATES = ("SR", "SPL", "PSC", "H-Coll", "timeout")
LABELS = {"social_wm": "Social-WM", "social_wm_plus": "Social-WM+ (ours)", "astar": "A*",
          "orca": "ORCA", "ppo_pointnav": "PPO point-nav (ours)", "falcon": "Falcon (ours)",
          "navthinker": "NavThinker (ours)"}
COLOURS = {"social_wm": "tab:red", "social_wm_plus": "tab:pink", "astar": "tab:blue", "orca": "tab:green",
           "ppo_pointnav": "tab:purple", "falcon": "tab:orange", "navthinker": "tab:brown"}


def pct(x) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def rate_cell(metrics: dict, key: str) -> str:
    """'48.0 [38.0, 58.0]': a rate in percent with its 95% interval (or without one if absent)."""
    if metrics.get(key) is None:
        return "-"
    ci = (metrics.get("ci95") or {}).get(key)
    return f"{pct(metrics[key])} [{pct(ci[0])}, {pct(ci[1])}]" if ci else pct(metrics[key])


def paper_reference(goal: str, method: str, family: str) -> list | None:
    """The paper's SR, SPL, PSC, H-Coll for a row of ours, or None where the paper has none."""
    numbers = paper_numbers()
    group = "social_hm3d" if family == "home" else "social_mp3d"
    if goal == "final_position":
        return numbers["main_results"][group].get(method)
    if method == "social_wm" and family == "home":
        return numbers["goal_settings"].get(goal)
    return None


def results_table(results: dict[str, dict], goal: str, family: str) -> str:
    header = ["method", "episodes", "SR %", "SPL %", "PSC %", "H-Coll %", "timeout %", "latency ms (median / p95)",
              "paper: SR %", "paper: SPL %", "paper: PSC %", "paper: H-Coll %"]
    rows = []
    for method, m in results.items():
        lat = m.get("latency_ms", {})
        ref = paper_reference(goal, method, family) or ["-"] * 4
        rows.append([LABELS.get(method, method), m["episodes"], *(rate_cell(m, k) for k in RATES),
                     f"{lat.get('median', 0):.1f} / {lat.get('p95', 0):.1f}", *ref])
    return md_table(header, rows)


def recovery_line(run_dir) -> str:
    """What the social_wm_plus row's recovery did, read from its episode logs (recovery_mode per step)."""
    from socialwm.planner.recovery import BACKOFF, HOLD

    modes, refused, n_adm, gave = [], [], [], []
    for path in sorted(Path(run_dir, "episodes").glob("*.npz")):
        with np.load(path, allow_pickle=False) as z:
            if "recovery_mode" in z.files:
                modes.append(z["recovery_mode"])
            if "guard_refused" in z.files:
                refused.append(z["guard_refused"])
                n_adm.append(z["n_admissible"])
            if "give_way" in z.files:
                gave.append(z["give_way"])
    if not modes:
        return "Social-WM+ (ours): no recovery log in its episodes."
    steps = np.concatenate(modes)
    fired = np.mean([bool((m == BACKOFF).any()) for m in modes])
    backed, held = 100 * np.mean(steps == BACKOFF), 100 * np.mean(steps == HOLD)
    guard = ""
    if refused:
        ref, adm = np.concatenate(refused), np.concatenate(n_adm)
        guard = (f"; its depth guard refused a candidate on {100 * np.mean(ref > 0):.1f}% of the steps, and on "
                 f"{100 * np.mean((ref > 0) & (adm == 0)):.1f}% none was left admissible after it (the robot waited)")
    if gave:
        g = np.concatenate(gave)
        episodes = 100 * np.mean([bool(x.any()) for x in gave])
        guard += (f"; it gave way to a pedestrian within its personal space (turning to look, then walking out of "
                  f"it) on {100 * np.mean(g):.1f}% of the steps, in {episodes:.0f}% of the episodes")
    parts = "route candidates, yield, replan" + (", depth guard" if refused else "") + (", give way" if gave else "")
    return (f"Social-WM+ (ours: {parts}): its no-progress detector fired in {100 * fired:.0f}% of the "
            f"{len(modes)} episodes; {backed:.1f}% of its steps backed off and {held:.1f}% held still for a "
            f"pedestrian to pass{guard} (docs/method.md, \"Social-WM+\").")


def load_log(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def pick_episodes(eval_dirs: dict[str, Path], n: int) -> list[str]:
    """Up to n episode ids, preferring ones where some method came within 1 m of a pedestrian."""
    first = next(iter(eval_dirs.values()))
    ids = sorted(p.stem for p in (first / "episodes").glob("*.npz"))
    close = []
    for eid in ids:
        d = np.inf
        for out in eval_dirs.values():
            log = load_log(out / "episodes" / f"{eid}.npz")
            d = min(d, float(nearest_human_distance(log["robot"], log["humans"]).min()))
        close.append((d > 1.0, eid))
    return [eid for _, eid in sorted(close)[:n]]


def topdown_figure(eval_dirs: dict[str, Path], episode_ids: list[str], family: str, collision_m: float,
                   path: Path) -> str:
    """Rows = episodes, columns = methods: walls, robot path, pedestrian paths, goal, collisions."""
    from socialwm.sim.scene import scene_from_id

    pyplot = plt()
    n_r, n_c = len(episode_ids), len(eval_dirs)
    fig, axes = pyplot.subplots(n_r, n_c, figsize=(3.6 * n_c, 3.6 * n_r), squeeze=False)
    for r, eid in enumerate(episode_ids):
        for c, (method, out) in enumerate(eval_dirs.items()):
            ax, log = axes[r, c], load_log(out / "episodes" / f"{eid}.npz")
            scene = scene_from_id(str(log["scene"]))
            for (x0, y0), (x1, y1) in scene.walls:
                ax.plot([x0, x1], [y0, y1], color="0.35", lw=1)
            robot, humans = log["robot"], log["humans"]
            for j in range(humans.shape[1]):
                ax.plot(humans[:, j, 0], humans[:, j, 1], color="0.6", lw=0.8, alpha=0.8)
                ax.plot(humans[-1, j, 0], humans[-1, j, 1], "o", color="0.5", ms=4)
            if "route" in log:
                ax.plot(log["route"][:, 0], log["route"][:, 1], ":", color="k", lw=0.8)
            ax.plot(robot[:, 0], robot[:, 1], color=COLOURS.get(method, "tab:purple"), lw=1.6)
            ax.plot(*robot[0, :2], "s", color="k", ms=4)
            ax.plot(*log["goal"], "*", color="gold", mec="k", ms=11)
            outcome = "timeout"
            if humans.shape[1]:
                hit = np.flatnonzero(nearest_human_distance(robot, humans) < collision_m)
                if hit.size:
                    outcome = "collision"
                    ax.plot(*robot[hit[0], :2], "x", color="red", ms=10, mew=2.5)
            if outcome != "collision" and np.linalg.norm(robot[-1, :2] - log["goal"]) <= 0.2 + 1e-6:
                outcome = "success"
            pad = 1.5
            pts = np.concatenate([robot[:, :2], log["goal"][None]])
            lo, hi = pts.min(0) - pad, pts.max(0) + pad
            ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1])
            ax.set_aspect("equal")
            ax.set_xticks([]), ax.set_yticks([])
            ax.set_title(f"{LABELS.get(method, method)}: {eid} ({outcome}, {len(robot) - 1} steps)", fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path, dpi=90)


def write_eval_report(report_dir, goal: str, family: str, results: dict[str, dict], eval_dirs: dict[str, Path],
                      settings: dict, plot_episodes: int, collision_m: float, name: str | None = None,
                      differences: list[str] | None = None) -> Path:
    """Write reports/<profile>/<name or eval_<goal>>.md; returns its path."""
    report_dir = Path(report_dir)
    name = name or f"eval_{goal}"
    fig_dir = report_dir / "figures"
    lines = [f"# Closed-loop evaluation: `{goal}` ({family} family, test split)", "",
             "Numbers measured by this run; 95% bootstrap intervals over episodes in brackets. The paper's "
             "published numbers (Habitat, " + ("Social-HM3D" if family == "home" else "Social-MP3D") +
             ") are in the right-hand column group for reference only: a different simulator, scenes, "
             "encoder and scale, so the two groups are not directly comparable.", "",
             results_table(results, goal, family), ""]
    for method in ("social_wm", "social_wm_plus"):
        if method in results and "fallback_rate" in results[method]:
            lines += [f"{LABELS[method]} had no admissible candidate at {100 * results[method]['fallback_rate']:.1f}% "
                      "of its steps on average.", ""]
    if "social_wm_plus" in eval_dirs:
        lines += [recovery_line(eval_dirs["social_wm_plus"]), ""]
    lines += ["Latency: per planning step, observation encoding included, measured inside the evaluation workers "
              "(one thread each, all cores busy); `make bench` measures it on an idle machine.", ""]
    if plot_episodes:
        ids = pick_episodes(eval_dirs, plot_episodes)
        if ids:
            fig = topdown_figure(eval_dirs, ids, family, collision_m, fig_dir / f"{name}_topdown.png")
            lines += ["## Episodes, top-down", "",
                      "Robot path (coloured), pedestrians (grey, dot = last position), reference route (dotted), "
                      "start (square), goal (star), first collision (red x). Episodes where someone came within "
                      "1 m of a pedestrian are shown first.", "", f"![top-down episodes](figures/{fig})", ""]
    if differences:
        lines += ["## How this setting differs from the paper's", ""] + [f"- {d}" for d in differences] + [""]
    lines += ["## Setting", "", md_table(["", "value"], [[k, v] for k, v in settings.items()]), ""]
    path = report_dir / f"{name}.md"
    io.write_text(path, "\n".join(lines))
    return path
