"""The image-goal diagnostics section of reports/<profile>/eval_<goal>.md, read from
artifacts/<profile>/eval_image/diagnostics.json (socialwm.eval.diagnostics; docs/metrics.md)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.metrics import approach_key
from socialwm.report.eval import COLOURS, LABELS, pct
from socialwm.report.figures import md_table, plt, save_figure

MARKER = "## How this setting differs from the paper's"
TITLE = "## Why image goals fail: diagnostics"
RANKINGS = {"imagined": "imagined (world model)", "rendered": "rendered (true views)", "oracle": "oracle (geodesic)",
            "selected": "planner's admissible choice"}


def _interval(value, ci, fmt) -> str:
    if value is None:
        return "-"
    return f"{fmt(value)} [{fmt(ci[0])}, {fmt(ci[1])}]" if ci else fmt(value)


def _m(x) -> str:
    return f"{x:.2f}"


def _rho(x) -> str:
    return "-" if x is None else f"{x:+.2f}"


def approach_table(per_method: dict, success_radius_m: float, radii_m) -> str:
    """Per method: the headline SR (at the success radius), SR within each wider radius, the median
    closest approach and the mean final share of route nodes passed."""
    header = ["method", "episodes", f"SR@{success_radius_m:g} % (headline)"] + \
             [f"{approach_key(r)} %" for r in radii_m] + ["median closest approach [m]", "route nodes passed %"]
    rows = []
    for method, a in per_method.items():
        if not a.get("episodes"):
            continue
        ci = a.get("ci95", {})
        rows.append([LABELS.get(method, method), a["episodes"], _interval(a["SR"], ci.get("SR"), pct)]
                    + [_interval(a[approach_key(r)], ci.get(approach_key(r)), pct) for r in radii_m]
                    + [_interval(a["closest_goal_m"], ci.get("closest_goal_m"), _m), pct(a.get("final_progress"))])
    return md_table(header, rows)


def progress_figure(per_method: dict, path: Path, dpi: int = 90) -> str | None:
    """Mean share of route nodes passed vs step, one line per method."""
    curves = {m: a["progress_curve"] for m, a in per_method.items() if a.get("progress_curve")}
    if not curves:
        return None
    pyplot = plt()
    fig, ax = pyplot.subplots(figsize=(4.8, 3.0))
    for method, curve in curves.items():
        ax.plot(np.arange(len(curve)), curve, color=COLOURS.get(method, "tab:purple"), label=LABELS.get(method, method))
    ax.set_xlabel("step")
    ax.set_ylabel("share of route nodes passed")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path, dpi=dpi)


def landscape_table(land: dict) -> str:
    """Rows = latent space x cost: Err@Min, argmin within 0.2 m, yaw error, Spearman by distance band."""
    summary = land.get("summary", {})
    bands = next((list(c["spearman"]) for s in summary.values() for c in s.values() if "spearman" in c), [])
    header = ["latent space", "cost", "nodes", "Err@Min [m]", "argmin within 0.2 m %", "argmin yaw error [deg]"] + \
             [f"Spearman {b} m" for b in bands]
    rows = []
    for space, per_cost in summary.items():
        for cost, s in per_cost.items():
            if not s.get("nodes"):
                continue
            rows.append([space, cost, s["nodes"], _interval(s["err_at_min_m"], s.get("err_at_min_ci95"), _m),
                         _interval(s["argmin_near"], s.get("argmin_near_ci95"), pct), f"{s['yaw_err_deg']:.0f}"]
                        + [_rho(s["spearman"].get(b)) for b in bands])
    return md_table(header, rows)


def ranking_table(rank: dict) -> str:
    header = ["rankings compared", "top-1 agreement %", "chance %", "mean Spearman of the K costs"]
    rows = []
    for key, val in rank.items():
        if not isinstance(val, dict) or "top1" not in val:
            continue
        a, b = key.split("_vs_")
        rows.append([f"{RANKINGS.get(a, a)} vs {RANKINGS.get(b, b)}", _interval(val["top1"], val.get("ci95"), pct),
                     pct(rank["chance"]), _rho(val.get("spearman"))])
    return md_table(header, rows)


def fidelity_line(rank: dict) -> list[str]:
    """The world model's static-scene fidelity: imagined vs rendered latent cosine per chunk step."""
    cos = rank.get("imagined_true_cos")
    if not cos:
        return []
    steps = ", ".join(f"{c:.3f}" for c in cos)
    return [f"Cosine similarity of the imagined latent to the rendered view's latent at chunk steps 1..{len(cos)} "
            f"(mean over states and candidates; the scene of the rendered views has no pedestrians): {steps}.", ""]


CHUNK_LABELS = {"stand": "stand", "forward_half": "forward, half speed", "forward": "forward", "back": "back off",
                "step_left": "step left", "step_right": "step right", "turn_left_half": "turn left, half rate",
                "turn_right_half": "turn right, half rate", "turn_left": "turn left", "turn_right": "turn right",
                "forward_left": "forward + left", "forward_right": "forward + right"}


def route_chunk_lines(rc: dict) -> list[str]:
    """The fixed-chunk section: how often each chunk ranks first, truly and in each world model's imagination."""
    models = rc.get("models", {})
    if not rc.get("states") or not models:
        return []
    names = rc["chunks"]
    planner = models.get("social_wm") or next(iter(models.values()))       # the true column's latent space
    header = ["chunk", "best on the true views %"] + [f"best in {m}'s imagination %" for m in models]
    rows = [[CHUNK_LABELS.get(n, n), pct(planner["true"]["best_share"].get(n))]
            + [pct(x["imagined"]["best_share"].get(n)) for x in models.values()] for n in names]
    agree = "; ".join(f"{m} {_interval(x['top1_vs_true'], x.get('ci95'), pct)} %" for m, x in models.items())
    return ["### Fixed chunks on the route (the world model alone)", "",
            f"{rc['states']} ideal states ({rc['how']}). Each chunk holds one action for the H steps. The true "
            "column is the planner's (social_wm) latent space; each model's agreement is with the true ranking in "
            f"its own space. Top-1 agreement with the true views: {agree} (chance {pct(rc['chance'])} %).", "",
            md_table(header, rows), ""]


def section_lines(diag: dict, goal: str, fig_dir: Path, name: str, dpi: int = 90) -> list[str]:
    """The diagnostics section of one image goal's report (markdown lines)."""
    lines = [TITLE, "", "From `eval_image/diagnostics.json` (docs/metrics.md). The headline SR stays at the "
             f"{diag['success_radius_m']:g} m success radius; the wider radii count an episode whose closest approach "
             "to the final goal (before the episode ended) came within them.", ""]
    per_method = diag.get("approach", {}).get(goal, {})
    if per_method:
        lines += [approach_table(per_method, diag["success_radius_m"], diag["radii_m"]), ""]
        fig = progress_figure(per_method, Path(fig_dir) / f"{name}_progress.png", dpi)
        if fig:
            lines += ["Progress along the reference route: the share of topological-memory nodes passed (the "
                      "memory replayed on the robot's positions, as the policy tracks it; held after the episode "
                      "ends, 1.0 after a success), mean over episodes.", "", f"![route progress](figures/{fig})", ""]
    land = diag.get("landscape")
    if land and land.get("nodes"):
        n_goal = sum(1 for n in land["nodes"] if n["goal"])
        g = land["grid"]
        lines += ["### Goal-cost landscape (encoder and renderer only)", "",
                  f"{len(land['nodes'])} node images ({n_goal} final goal(s)) of the test routes; views rendered "
                  f"without pedestrians on a {g['step_m']:g} m grid within {g['radius_m']:g} m of each node (free "
                  f"cells), at the node's yaw {', '.join(f'{y:+g}' for y in g['yaws_deg'])} deg, the node's own view "
                  "left out. Err@Min: distance of the lowest-cost view from the node; Spearman: rank correlation of "
                  "the cost with that distance in each band (positive = the cost grows away from the node). "
                  "'planner' is the world model's latent (projector of the encoder tokens), the space eq. 10 "
                  "compares.", "", landscape_table(land), ""]
    rank = diag.get("ranking", {}).get(goal)
    if rank and rank.get("states"):
        lines += ["### Candidate ranking at logged closed-loop states", "",
                  f"{rank['states']} planning steps of the Social-WM episodes, K = {rank['K']} candidates each, drawn "
                  "by the CVAE as the planner does (fresh draws) from the latent history rebuilt by replaying the "
                  f"episode with its logged actions (largest replay deviation {rank['replay_max_deviation_m']:.2g} m). "
                  "Imagined: the planner's image cost (eq. 10) on the world model's imagined latents; rendered: the "
                  "same cost on the views truly rendered at the candidate's kinematically integrated poses (static "
                  "scene, no pedestrians); oracle: the geodesic progress of the end pose toward the "
                  + ("subgoal node." if "subgoal" in goal else "goal.") + " Every candidate counts (no admissibility "
                  "mask), except in the last row: the candidate the planner would execute (its admissible choice "
                  "under tau, over the states with one).", "", ranking_table(rank), ""] + fidelity_line(rank)
    if "subgoal" in goal or "image_subgoal" not in diag.get("approach", {}):
        lines += route_chunk_lines(diag.get("route_chunks", {}))
    return lines


def add_to_report(path: Path, lines: list[str]) -> None:
    """Insert the section into an eval report before its paper-differences section (or at its end),
    replacing an earlier copy of it."""
    path = Path(path)
    text = path.read_text() if path.exists() else ""
    if TITLE in text:
        head, _, rest = text.partition(TITLE)
        nxt = rest.find("\n## ")
        text = head + (rest[nxt + 1:] if nxt >= 0 else "")
    block = "\n".join(lines) + "\n"
    text = text.replace(MARKER, block + MARKER, 1) if MARKER in text else text.rstrip("\n") + "\n\n" + block
    io.write_text(path, text)


def write_sections(diag: dict, report_dir: Path, goals, dpi: int = 90) -> list[Path]:
    """Add the section to reports/<profile>/eval_<goal>.md of each goal; returns the paths."""
    report_dir = Path(report_dir)
    out = []
    for goal in goals:
        name = f"eval_{goal}"
        path = report_dir / f"{name}.md"
        add_to_report(path, section_lines(diag, goal, report_dir / "figures", name, dpi))
        out.append(path)
    return out


def readme_lines(artifacts: Path) -> list[str]:
    """The README's short summary of the image-goal diagnostics (empty when stage 07 wrote none)."""
    path = Path(artifacts) / "eval_image" / "diagnostics.json"
    if not path.is_file():
        return []
    diag = io.read_json(path, "image diagnostics")
    radii = diag.get("radii_m", [])
    rows = []
    for goal, per_method in diag.get("approach", {}).items():
        a = per_method.get("social_wm", {})
        if not a.get("episodes"):
            continue
        ci = a.get("ci95", {})
        rank = diag.get("ranking", {}).get(goal, {})
        top1 = rank.get("imagined_vs_oracle", {})
        rows.append([f"[{goal}](eval_{goal}.md)", a["episodes"], _interval(a["SR"], ci.get("SR"), pct)]
                    + [_interval(a[approach_key(r)], ci.get(approach_key(r)), pct) for r in radii]
                    + [_m(a["closest_goal_m"]), pct(a.get("final_progress")),
                       f"{pct(top1.get('top1'))} (chance {pct(rank.get('chance'))})" if top1 else "-"])
    if not rows:
        return []
    header = ["goal", "episodes", f"SR@{diag['success_radius_m']:g} % (headline)"] + \
             [f"{approach_key(r)} %" for r in radii] + ["median closest approach [m]", "route nodes passed %",
                                                       "imagined vs oracle top-1 %"]
    return ["### Image goals: diagnostics", "",
            "Social-WM's closest approach to the goal, the SR within wider radii, the route progress and how often "
            "the planner's imagined image cost picks the candidate that truly progresses most; from "
            "`eval_image/diagnostics.json` (stage 07). Details, the cost landscape and the other rankings in each "
            "goal's report.", "", md_table(header, rows), ""]
