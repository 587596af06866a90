"""reports/<profile>/README.md: the setting, every paper table reproduced from artifacts, figures, videos.

Every number is read from the artifacts at run time; the paper's published numbers come only from
`paper_numbers.yaml` and always sit in their own column group, right of a `‖` column, headed
"paper: ...". A missing required artifact raises `ArtifactError` naming the file and the stage to
run; the optional ones (ablations, benchmarks) render as "not run".
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from socialwm import io
from socialwm.errors import ArtifactError
from socialwm.eval.config import ABLATIONS
from socialwm.eval.goals import SETTINGS
from socialwm.planner.config import FALLBACK_LABELS
from socialwm.report import image_diag
from socialwm.report import rl as rl_report
from socialwm.report.collisions import anatomy_section
from socialwm.report.config import ReportConfig
from socialwm.report.eval import LABELS, RATES, rate_cell
from socialwm.report.figures import md_table
from socialwm.report.paper import paper_numbers
from socialwm.sections import STAGE_SECTIONS

STAGES = {name: f"{i:02d} (`make {name}`)" for i, name in enumerate(STAGE_SECTIONS, 1)}  # stage -> how to run it
GOALS = {g.name: g.label for g in SETTINGS}
GOAL_STAGE = {g.name: g.stage for g in SETTINGS}
OURS_FOR_PAPER = {"habitat_official": "ppo_pointnav"}   # the paper's row -> ours, where the names differ
EXTENSION_ROWS = ("social_wm_plus",)                   # our rows beyond the paper's methods
PAPER_MAIN_ROWS = {"astar": "A*", "orca": "ORCA", "habitat_official": "Habitat-official", "falcon": "Falcon",
                   "navthinker": "NavThinker", "social_wm": "Social-WM"}
ID_ROWS = {"Latent WM": ("✗", "✗"), "+ Realizable ID": ("✓", "✗"), "Social-WM": ("✓", "✓")}
LATENT_KEYS = ("R2_x", "R2_y", "R2_yaw", "err_at_min_m", "regret_m")
SEP = "‖"
PER_STAGE_REPORTS = [("collect.md", "01 data collection"), ("encode_cache.md", "02 frozen-encoder cache"),
                     ("wm.md", "03 world model and residual diagnostic"), ("cvae.md", "04 CVAE proposer"),
                     ("localiser.md", "04 goal localiser (Social-WM+, ours)"),
                     ("train_rl.md", "05 learned baselines' training"),
                     ("eval_final_position.md", "06 closed loop, final position"),
                     ("eval_position_subgoal.md", "06 closed loop, position subgoal"),
                     ("eval_transfer_final_position.md", "06 closed loop, zero-shot transfer"),
                     ("eval_image_subgoal.md", "07 closed loop, image subgoal"),
                     ("eval_final_image.md", "07 closed loop, final image"),
                     ("ablations.md", "08 ablations"), ("bench.md", "benchmarks (`make bench`)"),
                     ("bench_planner.md", "planning-latency benchmark (`make bench-planner`)")]
EXISTING_FIGURES = [("wm_loss_curves.png", "world-model training curves (stage 03)"),
                    ("wm_roc.png", "residual ROC, observed and imagined transitions (stage 03)"),
                    ("wm_residual_hist.png", "residual histograms, blocked vs free (stage 03)"),
                    ("cvae_loss_curves.png", "CVAE training curves (stage 04)"),
                    ("cvae_samples.png", "CVAE sampled chunks on held-out contexts (stage 04)"),
                    ("collect_frames.png", "egocentric frames of one collected episode (stage 01)"),
                    ("eval_final_position_topdown.png", "closed-loop episodes, final position (stage 06)"),
                    ("eval_transfer_final_position_topdown.png", "closed-loop episodes, transfer family (stage 06)")]


# ------------------------------------------------------------------------------------------------
# reading artifacts
# ------------------------------------------------------------------------------------------------
def need(path: Path, what: str, stage: str) -> Path:
    """The path of a required artifact, or ArtifactError naming it and the stage that writes it."""
    if not Path(path).is_file():
        raise ArtifactError(f"{path}: missing {what}; run stage {STAGES.get(stage, stage)}")
    return Path(path)


def read_required(path: Path, what: str, stage: str, keys: tuple = ()) -> dict:
    data = io.read_json(need(path, what, stage), what)
    missing = [k for k in keys if k not in data]
    if missing:
        raise ArtifactError(f"{path}: {what} lacks {missing}; rerun stage {STAGES.get(stage, stage)}")
    return data


def read_metrics(path: Path, stage: str) -> dict:
    return read_required(path, "evaluation metrics", stage, ("episodes", "SR", "SPL", "PSC", "H-Coll", "ci95"))


def read_optional(path: Path) -> dict | None:
    return io.read_json(path, "file") if Path(path).is_file() else None


def load_ablations(root: Path) -> dict[str, dict | None]:
    """{name: {"rows": ..., "meta": ...} or None when stage 08 has not written it}."""
    out = {}
    for name in ABLATIONS:
        rows = read_optional(root / "ablations" / f"{name}.json")
        out[name] = (None if rows is None
                     else {"rows": rows, "meta": read_optional(root / "ablations" / f"{name}.meta.json") or {}})
    return out


# ------------------------------------------------------------------------------------------------
# cells and tables
# ------------------------------------------------------------------------------------------------
def value_cell(m: dict, key: str, digits: int = 3) -> str:
    v = m.get(key)
    if v is None:
        return "-"
    ci = (m.get("ci95") or {}).get(key)
    return f"{v:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" if ci else f"{v:.{digits}f}"


def latency_cell(m: dict) -> str:
    lat = m.get("latency_ms") or {}
    if lat.get("median") is None:
        return "-"
    return f"{lat['median']:.1f} / {lat['p95']:.1f}" if lat.get("p95") is not None else f"{lat['median']:.1f}"


def paper_cells(values, digits=2) -> list[str]:
    """The paper's numbers as printed: `digits` decimals (one int for all, or one per column)."""
    digits = [digits] * len(values) if isinstance(digits, int) else digits
    return [f"{v:.{d}f}" if isinstance(v, (int, float)) else str(v) for v, d in zip(values, digits)]


def compare_table(first: list[str], ours: list[str], paper: list[str], rows: list[tuple[list, list, list]]) -> str:
    """Markdown table: label columns, our columns, the `‖` separator, then 'paper: ...' columns."""
    header = first + ours + [SEP] + [f"paper: {c}" for c in paper]
    return md_table(header, [[*a, *b, SEP, *c] for a, b, c in rows])


def not_run(n: int) -> list[str]:
    return ["not run"] + ["-"] * (n - 1)


# ------------------------------------------------------------------------------------------------
# the README's sections
# ------------------------------------------------------------------------------------------------
def main_results_tables(root: Path, methods: tuple[str, ...], transfer: bool) -> tuple[list[str], dict]:
    pn = paper_numbers()["main_results"]
    cols = ["SR %", "SPL %", "PSC %", "H-Coll %"]
    ours_cols = ["episodes", "SR %", "SPL %", "PSC %", "H-Coll %", "timeout %"]
    lines, used = [], {}
    for family, base, group, label in (("home", "eval", "social_hm3d", "Social-HM3D"),
                                       ("transfer", "eval_transfer", "social_mp3d", "Social-MP3D")):
        if family == "transfer" and not transfer:
            lines += [f"### Zero-shot transfer family (stands for {label})", "",
                      "not run: `eval.transfer_episodes` is 0 in this profile.", ""]
            continue
        metrics = {m: read_metrics(root / base / "final_position" / m / "metrics.json", "eval_position")
                   for m in methods}
        used[family] = metrics
        rows = []
        for key, name in PAPER_MAIN_ROWS.items():
            ours_key = OURS_FOR_PAPER.get(key, key)          # our learned rows carry our names
            m = metrics.get(ours_key)
            ours = [m["episodes"], *(rate_cell(m, k) for k in RATES)] if m else ["not run"] + ["-"] * 5
            label = name if ours_key in ("astar", "orca", "social_wm") else \
                f"{LABELS[ours_key].removesuffix(' (ours)')} (ours; paper row: {name})"
            rows.append(([label], ours, paper_cells(pn[group][key])))
        for key in EXTENSION_ROWS:                         # ours beyond the paper: no paper row
            if key in metrics:
                m = metrics[key]
                rows.append(([LABELS[key]], [m["episodes"], *(rate_cell(m, k) for k in RATES)], ["-"] * len(cols)))
        title = ("Home family (stands for Social-HM3D; test split)" if family == "home"
                 else "Zero-shot transfer family (stands for Social-MP3D; never trained on)")
        lines += [f"### {title}", "",
                  f"Left of {SEP}: ours, this run, position goal (`final_position`), 95% bootstrap intervals over "
                  f"episodes. Right of {SEP}: the paper's published numbers (Habitat 3.0, {label}), "
                  "for reference only.", "",
                  compare_table(["method"], ours_cols, cols, rows), ""]
    return lines, used


def pedestrian_section(root: Path, methods: tuple[str, ...], clearance_m: float) -> list[str]:
    """Every method on final_position (home) with the default pedestrians and with pedestrians that do not
    stop short of the robot (stage 06's `eval.clearance_off` run), the same episodes."""
    from socialwm.eval.experiment import CLEARANCE_OFF_DIR

    rows = []
    for m in methods:
        base = read_optional(root / "eval" / "final_position" / m / "metrics.json")
        off = read_optional(root / CLEARANCE_OFF_DIR / "final_position" / m / "metrics.json")
        if base and off:
            rows.append([LABELS.get(m, m), base["episodes"], *(rate_cell(base, k) for k in ("SR", "H-Coll", "timeout")),
                         *(rate_cell(off, k) for k in ("SR", "H-Coll", "timeout"))])
    if not rows:
        return []
    return ["### Pedestrian behaviour", "",
            f"Final position, home family, the same episodes, ours only. First our default pedestrians, which stop "
            f"{clearance_m:.2f} m short of the robot (`sim.humans.robot_clearance_m`); then (clearance 0) pedestrians "
            "that do not, so a robot that only waits is walked into. 95% bootstrap intervals.", "",
            md_table(["method", "episodes", "SR %", "H-Coll %", "timeout %", "SR % (clearance 0)",
                      "H-Coll % (clearance 0)", "timeout % (clearance 0)"], rows), ""]


def goal_table(root: Path, abl: dict | None) -> list[str]:
    pn = paper_numbers()["goal_settings"]
    rows = []
    if abl is not None:
        source = f"`ablations/goals.json` (stage 08; {_meta_line(abl['meta'])})"
        get = lambda goal: abl["rows"].get(GOALS[goal])
    else:
        source = "`eval/<goal>/social_wm/metrics.json` (stages 06 and 07)"
        get = lambda goal: read_metrics(root / "eval" / goal / "social_wm" / "metrics.json", GOAL_STAGE[goal])
    for goal, name in GOALS.items():
        m = get(goal)
        ours = [m["episodes"], *(rate_cell(m, k) for k in RATES)] if m else not_run(6)
        rows.append(([name, "Social-WM"], ours, paper_cells(pn[goal])))
    plus = []                            # ours, not the paper's: image goals placed on the map (stage 07)
    for goal in ("final_image", "image_subgoal"):
        m = read_optional(root / "eval" / goal / "social_wm_plus" / "metrics.json")
        if m:
            plus.append(([GOALS[goal], "Social-WM+ (ours)"], [m["episodes"], *(rate_cell(m, k) for k in RATES)],
                         ["-"] * 4))
    text = [f"Home family, test split. Social-WM from {source}. Paper: Social-HM3D.", ""]
    if plus:
        text += ["Social-WM+ (ours, not in the paper) on image goals: its goal localiser places the goal images on the "
                 "scene's map (a depth CNN on the RGB view, matched to the walls; docs/method.md, \"Image goals by "
                 "localisation\") and it plans toward that place as toward a position goal; from "
                 "`eval/<goal>/social_wm_plus/metrics.json` (stage 07). The paper has no such row.", ""]
    return text + [compare_table(["goal guidance", "method"], ["episodes", "SR %", "SPL %", "PSC %", "H-Coll %",
                                                                "timeout %"],
                                 ["SR %", "SPL %", "PSC %", "H-Coll %"], rows + plus), ""]


def _meta_line(meta: dict) -> str:
    parts = [f"{k} {meta[k]}" for k in ("goal", "episodes") if meta.get(k)]
    return ", ".join(parts) or ("settings below" if meta.get("settings") else "no meta file")


def _meta_notes(meta: dict) -> list[str]:
    out = []
    if meta.get("settings"):
        out += ["Settings: " + "; ".join(f"{k} = {v}" for k, v in meta["settings"].items()) + ".", ""]
    if meta.get("notes"):
        out += [f"- {n}" for n in meta["notes"]] + [""]
    return out


def _not_run_line(root: Path, name: str) -> str:
    return (f"**not run**: `{root.parent.name}/{root.name}/ablations/{name}.json` does not exist; run stage 08 "
            f"(`make ablations PROFILE={root.name}`) to fill our columns.")


def planners_table(root: Path, abl: dict | None) -> list[str]:
    pn = paper_numbers()["planners"]
    rows = []
    for name in ("MPC", "CVAE", "Diffusion Policy"):
        m = abl["rows"].get(name) if abl else None
        ours = [m["episodes"], *(rate_cell(m, k) for k in ("SR", "SPL", "PSC", "H-Coll")), latency_cell(m)] if m \
            else not_run(6)
        rows.append(([name], ours, paper_cells(pn[name], [2, 2, 2, 2, 0])))
    lines = ["Social-WM dynamics and safety evaluation fixed, the proposer / optimiser swapped; image-subgoal "
             f"setting as in the paper. Paper latency on an {pn['latency_device']}.", ""]
    lines += ([_not_run_line(root, "planners"), ""] if abl is None else [f"Ours: {_meta_line(abl['meta'])}.", ""])
    lines += [compare_table(["planner"],
                            ["episodes", "SR %", "SPL %", "PSC %", "H-Coll %", "latency ms (median / p95)"],
                            ["SR %", "SPL %", "PSC %", "H-Coll %", "latency ms"], rows), ""]
    return lines + (_meta_notes(abl["meta"]) if abl else [])


def _on_demand_not_run(root: Path, name: str) -> list[str]:
    return [f"**not run** (not in the default `ablations.run`): `make ablation NAME={name} "
            f"PROFILE={root.name}` fills this table.", ""]


def _steps_per_m_cell(m: dict) -> str:
    return "-" if m.get("steps_per_m") is None else f"{m['steps_per_m']:.1f}"


def admission_table(root: Path, abl: dict | None) -> list[str]:
    """Ours, no paper counterpart: the admissibility rule and the fallback swapped one at a time."""
    if abl is None:
        return _on_demand_not_run(root, "admission")
    rows = []
    for name, m in abl["rows"].items():
        tau = "-" if m.get("tau") is None else f"{m['tau']:.3f}"
        rej = "-" if m.get("reject_free") is None else \
            f"{100 * m['reject_free']:.0f} / {100 * (m.get('reject_blocked') or 0):.0f}"
        spm = _steps_per_m_cell(m)
        fallback = FALLBACK_LABELS.get(m.get("fallback"), "-")
        rows.append([name, tau, rej, fallback, m["episodes"],
                     *(rate_cell(m, k) for k in ("SR", "H-Coll", "timeout", "PSC")), spm,
                     f"{100 * (m.get('fallback_rate') or 0):.1f}"])
    method = LABELS.get(abl["meta"].get("settings", {}).get("method"), "Social-WM")
    lines = [f"{method} on the fixed home test episodes ({_meta_line(abl['meta'])}): the stage's tau (the params "
             "row) against tau at the other calibration rules on the same validation chunks, every candidate "
             "admitted, and the other fallback. Not in the paper.", ""]
    lines += [md_table(["variant", "tau", "rejected free / blocked val. chunks %", "fallback", "episodes", "SR %",
                        "H-Coll %", "timeout %", "PSC %", "steps / m", "no admissible %"], rows), ""]
    return lines + _meta_notes(abl["meta"])


def _paired_cell(m: dict, key: str, scale: float = 100.0) -> str:
    pd_ = (m.get("paired") or {}).get(key)
    if not pd_:
        return "-"
    lo, hi = pd_["ci95"]
    return f"{scale * pd_['diff']:+.1f} [{scale * lo:+.1f}, {scale * hi:+.1f}]"


def yield_table(root: Path, abl: dict | None) -> list[str]:
    """Ours, no paper counterpart: Social-WM+ with each yield move, paired against the params row."""
    if abl is None:
        return _on_demand_not_run(root, "yield")
    rows = []
    for name, m in abl["rows"].items():
        guard, space = m.get("depth_guard"), m.get("personal_space_m")
        rows.append([name, m.get("backoff_steps", "-"), "-" if guard is None else ("yes" if guard else "no"),
                     "-" if space is None else (f"{space:g} m" if space > 0 else "no"), m["episodes"],
                     *(rate_cell(m, k) for k in ("SR", "H-Coll", "timeout", "PSC")), _steps_per_m_cell(m),
                     *(_paired_cell(m, k) for k in ("SR", "H-Coll", "PSC"))])
    lines = [f"Social-WM+ on the fixed home test episodes ({_meta_line(abl['meta'])}): how it yields when the "
             "no-progress detector fires, the fixed back-off primitives against turning toward a free map point "
             "beside or behind the blocked way and walking to it, and the params' move with its depth guard (it "
             "refuses the candidates that walk into a pedestrian the depth camera saw) toggled and with its give-way "
             "(a robot that would stand within a pedestrian's personal space turns to look, then walks out of it) "
             "toggled (docs/method.md, \"Social-WM+\"). Not in the paper.", ""]
    lines += [md_table(["yield move", "backoff steps", "depth guard", "give way", "episodes", "SR %", "H-Coll %",
                        "timeout %", "PSC %", "steps / m", "paired: SR points", "paired: H-Coll points",
                        "paired: PSC points"],
                       rows), ""]
    return lines + _meta_notes(abl["meta"])


def realizable_table(root: Path, abl: dict | None, diagnostic: dict) -> list[str]:
    pn = paper_numbers()["realizable_id"]
    rows = []
    for name, (lid, safety) in ID_ROWS.items():
        m = abl["rows"].get(name) if abl else None
        ours = [m["episodes"], *(rate_cell(m, k) for k in ("SR", "SPL", "PSC", "H-Coll"))] if m else not_run(5)
        rows.append(([name, lid, safety], ours, paper_cells(pn[name])))
    lines = ["Image-subgoal setting, MPC planner (as in the paper).", ""]
    lines += ([_not_run_line(root, "realizable_id"), ""] if abl is None else [f"Ours: {_meta_line(abl['meta'])}.", ""])
    lines += [compare_table(["variant", "L_id", "safety eval."], ["episodes", "SR %", "SPL %", "PSC %", "H-Coll %"],
                            ["SR %", "SPL %", "PSC %", "H-Coll %"], rows), ""]
    lines += _meta_notes(abl["meta"]) if abl else []
    variants = diagnostic.get("variants") or {}
    if variants:
        lines += ["Transition level (stage 03, held-out episodes; no paper counterpart): AUROC of the residual, "
                  "blocked vs free: " + "; ".join(
                      f"`{v}` observed {_f(x.get('auroc', {}).get('all'))}, imagined {_f(x.get('imagined_auroc'))}"
                      for v, x in variants.items()) + ". Details in [wm.md](wm.md).", ""]
    return lines


def _f(x, digits=3) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def residual_table(diagnostic: dict) -> list[str]:
    res = paper_numbers()["residual"]
    d = diagnostic
    interval, by_deficit = d.get("auroc_interval"), d.get("auroc_by_deficit")
    rows = []
    for name in ("all", "easy", "hard"):
        sub = {"blocked": d["resid_blocked_mean"], "free": d["resid_free_mean"]} if name == "all" \
            else (d.get("subset_resid_mean") or {}).get(name, {})
        auroc = _f(d["auroc"].get(name))
        if name == "all" and interval and interval.get("ci95"):
            auroc += f" [{interval['ci95'][0]:.3f}, {interval['ci95'][1]:.3f}]"
        frac = (d.get("blocked_fraction") or {}).get(name)
        rows.append(([name.capitalize()], [_f(frac), _f(sub.get("blocked"), 2), _f(sub.get("free"), 2), auroc],
                     [f"{res['blocked_fraction'][name]:.3f}", *paper_cells(res[name], [2, 2, 3])]))
    lines = [f"`train_wm/diagnostic.json`: {d['n_transitions']} observed transitions of {d['n_episodes']} held-out "
             f"episodes (ours) vs 22,512 of 584 (paper). Residual = ||a - I(z_t, z_t+1 - z_t)||_xy in normalised "
             "action units (each axis's bounds mapped to [-1, 1]; the paper does not state its units).", "",
             compare_table(["subset"], ["blocked frac.", "blocked resid.", "free resid.", "AUROC"],
                           ["blocked frac.", "blocked resid.", "free resid.", "AUROC"], rows), "",
             f"ID-model MAE on free transitions: ours {_f(d['id_mae_free'])} ‖ paper: {res['id_mae_free']:.2f}. "
             f"Subsets: {d.get('subsets', 'see wm.md')}.", ""]
    if interval and interval["n_boot"]:
        lines += [f"AUROC interval: 95% percentile bootstrap over held-out episodes ({interval['n_boot']} resamples) "
                  "of the same residuals (stage 03, `train_wm/diagnostic.json`).", ""]
    if by_deficit:
        n_blocked = max(sum(r["n_blocked"] for r in by_deficit), 1)

        def span(r):
            return f"≥ {100 * r['lo_m']:.0f} cm" if r["hi_m"] is None else \
                f"{100 * r['lo_m']:.0f}-{100 * r['hi_m']:.0f} cm"
        lines += ["How detectable a cut is by its size (ours; not in the paper): AUROC of the same residuals for the "
                  "blocked transitions whose translation deficit ||nominal - realized||_xy lies in each bin, against "
                  "every free transition. A cut of a few centimetres barely changes the next frame, so it scores "
                  "like a free step and pulls the overall AUROC down.", "",
                  md_table(["translation deficit", "blocked transitions", "share of blocked", "AUROC vs free"],
                           [[span(r), r["n_blocked"],
                             f"{r['n_blocked'] / n_blocked:.2f}",
                             _f(r["auroc"])] for r in by_deficit]), ""]
    return lines


def latent_table(root: Path, abl: dict | None) -> list[str]:
    pn = paper_numbers()["latent"]
    names = list(pn["columns"])
    row_names = [r for r in pn if r != "columns"]
    if abl:
        row_names = [r for r in abl["rows"]] + [r for r in row_names if r not in abl["rows"]]
    rows = []
    for name in row_names:
        m = abl["rows"].get(name) if abl else None
        ours = [value_cell(m, k, 2 if k.startswith("R2") else 3) for k in LATENT_KEYS] if m else not_run(5)
        ref = paper_cells(pn[name], [2, 2, 2, 3, 3]) if name in pn else ["-"] * len(names)
        rows.append(([name], ours, ref))
    lines = ["Pose decodability (R² of a probe predicting the relative motion of a frame pair) and latent goal "
             "ranking (Err@Min, Regret in metres) on the same frame pairs.", ""]
    lines += ([_not_run_line(root, "latent"), ""] if abl is None else [f"Ours: {_meta_line(abl['meta'])}.", ""])
    lines += [compare_table(["representation"], ["R²_x", "R²_y", "R²_yaw", "Err@Min m", "Regret m"],
                            ["R²_x", "R²_y", "R²_yaw", "Err@Min m", "Regret m"], rows), ""]
    lines += latent_spread_lines(abl["rows"] if abl else {})
    return lines + (_meta_notes(abl["meta"]) if abl else [])


def latent_spread_lines(rows: dict) -> list[str]:
    """One line on what makes up each row's Err@Min (socialwm.latent.probe.err_at_min_spread); none for an
    older ablation file without it."""
    parts = [f"{name} median {m['err_at_min_median_m']:.2f} m, {100 * m['far_pick_share']:.0f}% over "
             f"{m['far_pick_m']:g} m adding {m['far_pick_mean_m']:.2f} m" for name, m in rows.items()
             if m and "far_pick_share" in m]
    if not parts:
        return []
    return ["Err@Min is a mean over the goals; its median, and the goals whose lowest-cost candidate lies far from "
            "the goal (a look-alike view, not a near one) with what they add to the mean: "
            + "; ".join(parts) + ".", ""]


def setting_section(profile: str, run: dict, stats: dict, manifest: dict, wm_cfg: dict, wm_params: int,
                    cvae: dict, sim_cfg, episodes: dict, tau: dict | None, planner_cfg=None) -> list[str]:
    data = paper_numbers()["data"]
    cam = sim_cfg.camera
    commits = run.get("stage_commits") or {}
    stages = run.get("stages") or {}
    # in stage order; this stage is not timed yet (its entry, if any, is a previous run's)
    timed = {name: stages[name] for name in STAGE_SECTIONS if name in stages and name != "report"}
    starts = [t for name, t in (run.get("stage_started") or {}).items() if name in timed]
    stage_rows = [[name, f"{sec:.0f}", f"{sec / 60:.1f}", f"`{commits[name]}`" if name in commits else "-"]
                  for name, sec in timed.items()]
    total = sum(timed.values())
    stage_rows.append(["**total**", f"{total:.0f}", f"{total / 60:.1f}", ""])
    enc = (f"{manifest['encoder']} (frozen; `{manifest['weights']['file']}`, "
           f"sha256 {manifest['weights']['sha256'][:12]}...)")
    facts = [["profile", f"`{profile}`"], ["git commit (last stage run)", f"`{run.get('git_commit', 'unknown')}`"],
             ["machine", run.get("machine", "unknown")],
             ["started / finished", f"{min(starts) if starts else run.get('started')} / {run.get('finished')}"],
             ["simulator", "2D crowd world (pymunk physics, ORCA pedestrians, ray-cast egocentric RGB "
                           f"{cam.width}x{cam.height}, {cam.hfov_deg:g} deg FOV), procedural floorplans"],
             ["encoder", enc + f", {manifest['image_size']} px, {manifest['tokens']} tokens x {manifest['dim']} dims"],
             ["world model", f"M={wm_cfg['tokens']} x D={wm_cfg['dim']}, {wm_cfg['layers']} layers, "
                             f"{wm_cfg['heads']} heads, T={wm_cfg['history_len']}, H={wm_cfg['horizon_len']}; "
                             f"{wm_params / 1e6:.2f}M trainable parameters"],
             ["CVAE proposer", f"{cvae.get('parameters', 0) / 1e6:.2f}M parameters, "
                               f"K={cvae.get('k')} in its evaluation"],
             ["data (train + val)", f"{stats['episodes']} episodes, {stats['transitions']} transitions, "
                                    f"{100 * stats['blocked_fraction']:.1f}% blocked, {stats['scenes']} scenes"],
             ["test episodes", ", ".join(f"{k} {v}" for k, v in episodes.items())]]
    if tau:
        facts.append(["tau (admissibility)",
                      f"{tau['tau']:.3f} ({tau.get('rule', '?')}; chunk AUROC {_f(tau.get('auroc_chunks'))})"])
    diffs = [
        f"**Simulator**: our 2D pymunk crowd world with ray-cast RGB at {cam.width}x{cam.height}, not Habitat 3.0 with "
        "Social-HM3D / Social-MP3D scans and humanoid avatars; `home` stands for Social-HM3D, `transfer` "
        "(another floorplan generator, textures and crowd density) for Social-MP3D.",
        f"**Encoder**: frozen {manifest['encoder']} at {manifest['image_size']} px, not DINOv2 ViT-S/14 at 224 px "
        "(DINOv2 weights cannot be downloaded here; see docs/method.md).",
        f"**Model scale**: world model D={wm_cfg['dim']}, {wm_cfg['layers']} layers, T={wm_cfg['history_len']}, "
        f"H={wm_cfg['horizon_len']} ({wm_params / 1e6:.1f}M parameters) vs the paper's D=384, 6 layers, T=H=8 "
        f"(~{paper_numbers()['efficiency']['params_m']['social_wm']}M).",
        f"**Data**: {stats['episodes']} collected episodes / {stats['transitions']} transitions over {stats['scenes']} "
        f"scenes vs the paper's {data['train_episodes']} / {data['transitions']} over {data['train_scenes']} training "
        f"scenes; blocked {100 * stats['blocked_fraction']:.1f}% vs {data['blocked_fraction_pct']}%.",
        "**Evaluation**: fixed test episodes, " + "; ".join(f"{k} {v}" for k, v in episodes.items()) + " (the paper's "
        "Social-HM3D / Social-MP3D test sets are larger); every rate has a 95% bootstrap interval over episodes.",
        "**Baselines**: A* and ORCA follow the geodesic route; ORCA reads exact pedestrian states and our pedestrians "
        "reciprocate, so it is far stronger here than in the paper. Habitat-official, Falcon and NavThinker are our "
        "reductions trained by stage 05 (PPO point-nav, Falcon, NavThinker; the section \"Learned baselines\").",
    ]
    if planner_cfg is not None:
        p = planner_cfg
        diffs.append(
            f"**Planner**: {p.proposals()}; c_safe residual `{p.safety_metric}`"
            + (" (each axis scaled by the ID head's predicted std; the paper's plain xy norm is `xy`)"
               if p.safety_metric != "xy" else "")
            + f"; position goals' distance `{p.position_distance}`"
            + (" (on the scene map, walls only; the paper's eq. 9 is Euclidean)" if p.position_distance != "euclidean"
               else "") + ".")
    return (["## Setting", "", md_table(["", "value"], facts), "",
             "Wall time of each stage's last run (`run.json`; this report stage is added there when it finishes, "
             "after this table is written):", "",
             md_table(["stage", "seconds", "minutes", "git commit"], stage_rows), "",
             "### How this setting differs from the paper's", ""] + [f"- {d}" for d in diffs] + [""])


# ------------------------------------------------------------------------------------------------
# figures, videos and latency
# ------------------------------------------------------------------------------------------------
@dataclass
class Inputs:
    """The artifacts the README is built from (required ones checked before anything is written)."""

    stats: dict
    manifest: dict
    diagnostic: dict
    wm_path: Path
    cvae: dict
    run: dict
    ablations: dict
    tau: dict | None
    bench_planner: dict | None


def read_inputs(root: Path, report_dir: Path, methods: tuple[str, ...]) -> Inputs:
    """Every input of the README; a missing required one raises ArtifactError."""
    stats = read_required(root / "collect" / "stats.json", "collect stats", "collect",
                          ("episodes", "transitions", "blocked_fraction", "scenes"))
    manifest = read_required(root / "encode_cache" / "manifest.json", "encode-cache manifest", "encode_cache",
                             ("encoder", "weights", "tokens", "dim", "image_size"))
    diagnostic = read_required(root / "train_wm" / "diagnostic.json", "residual diagnostic", "train_wm",
                               ("auroc", "resid_blocked_mean", "resid_free_mean", "id_mae_free", "n_transitions",
                                "n_episodes"))
    wm_path = need(root / "train_wm" / "social_wm" / "model.pt", "world-model checkpoint", "train_wm")
    cvae = read_required(root / "train_cvae" / "summary.json", "CVAE summary", "train_cvae")
    run = read_required(report_dir / "run.json", "run record (every stage writes it)", "collect", ("stages",))
    for goal in GOALS:
        read_metrics(root / "eval" / goal / "social_wm" / "metrics.json", GOAL_STAGE[goal])
    for m in methods:
        read_metrics(root / "eval" / "final_position" / m / "metrics.json", "eval_position")
    if "social_wm" not in methods:
        raise ArtifactError("eval.methods lacks social_wm: the report needs its closed-loop runs (stage 06)")
    return Inputs(stats, manifest, diagnostic, wm_path, cvae, run, load_ablations(root),
                  read_optional(root / "eval" / "planner_calibration.json"),
                  read_optional(report_dir / "bench_planner.json"))


def episode_counts(root: Path, main_metrics: dict, transfer: bool) -> dict[str, int]:
    """{family: number of test episodes} of the closed-loop runs."""
    episodes = {"home": main_metrics["home"]["social_wm"]["episodes"]}
    image = read_optional(root / "eval" / "image_subgoal" / "social_wm" / "metrics.json")
    if image is not None and image["episodes"] != episodes["home"]:
        episodes["home, image goals"] = image["episodes"]      # eval.image_episodes
    if transfer:
        episodes["transfer"] = main_metrics["transfer"]["social_wm"]["episodes"]
    return episodes


def realizable_section(held, windows: list[tuple[int, int]], sim_cfg, cfg: ReportConfig, fig_dir: Path,
                       written: list[str]) -> list[str]:
    """The nominal-vs-realizable figure of the held-out windows and its table."""
    from socialwm.report import qualitative as q

    if not windows:
        return ["No held-out window with a gate-cut step near a pedestrian: the nominal-vs-realizable figure "
                "is skipped.", ""] if cfg.qualitative_examples else []
    name, examples = q.realizable_figure(held, windows, sim_cfg, fig_dir / "report_realizable.png", cfg.figure_dpi,
                                         cfg.neighbour_pool_frames)
    written.append(f"figures/{name}")
    return [
        "### Nominal vs realizable futures (paper Fig. \"qualitative\")", "",
        f"Held-out (val split) windows where the collection's keep-out gate cut the robot's chunk near a pedestrian "
        f"(rule: the pedestrian is outside the keep-out at the start and within 1.5 m; most gate-cut steps in the "
        f"H={held.wm.cfg.horizon_len} chunk first, then the longest nominal translation; one window per episode). "
        "Left: the recorded nominal chunk (solid purple) and the realizable motion the ID head infers from the "
        "world model's *imagined* transitions (dashed orange), both integrated with `integrate_chunk` from the robot's "
        "pose (black circle); black dotted: what the robot actually did; yellow disc: the pedestrian's collision "
        f"radius ({sim_cfg.episode.collision_dist_m} m), dashed ring: the gate distance ({sim_cfg.gate.distance_m} m). "
        "Right, top: the recorded future frames; bottom: the val frame (from another episode) whose latent is "
        "nearest to each imagined latent (L2 after the projector). The paper proposes the chunk with the CVAE; "
        "we use the recorded chunk so that its true outcome is known.", "",
        f"![nominal vs realizable](figures/{name})", "",
        md_table(["window", "gate-cut steps", "mean residual (normalised)", "nominal end-point shift [m]",
                  "realizable end-point shift [m]", "actual end-point shift [m]"],
                 [[f"val episode {ex['episode']} ({ex['scene']}), step {ex['step']}", int(ex["blocked"].sum()),
                   f"{ex['resid'].mean():.2f}",
                   f"{np.linalg.norm(ex['nominal_xy'][-1, :2] - ex['nominal_xy'][0, :2]):.2f}",
                   f"{np.linalg.norm(ex['realizable_xy'][-1, :2] - ex['realizable_xy'][0, :2]):.2f}",
                   f"{np.linalg.norm(ex['actual'][-1, :2] - ex['actual'][0, :2]):.2f}"] for ex in examples]), ""]


def comparison_section(eval_dirs: dict[str, Path], sim_cfg, cfg: ReportConfig, fig_dir: Path,
                       written: list[str]) -> tuple[list[str], str]:
    """(lines, episode id): every method on the test episode picked by `pick_comparison_episode`."""
    from socialwm.report import qualitative as q

    eid, rule = q.pick_comparison_episode(eval_dirs)
    name = q.comparison_figure(eval_dirs, eid, sim_cfg, fig_dir / "report_closed_loop.png", cfg.figure_dpi)
    written.append(f"figures/{name}")
    return ["### Closed loop near a pedestrian (paper Fig. \"qualitative comparison\")", "",
            f"Test episode `{eid}` (final position goal), every method on the same episode. Rule: {rule}. "
            "Right: each robot's distance to the nearest pedestrian over the episode.", "",
            f"![closed-loop comparison](figures/{name})", ""], eid


def failure_section(eval_dir: Path, sim_cfg, cfg: ReportConfig, fig_dir: Path,
                    written: list[str]) -> tuple[list[str], str | None]:
    """(lines, episode id or None): the Social-WM timeout with the most waits, when there is one."""
    from socialwm.report import qualitative as q

    fail_id = q.pick_failure_episode(eval_dir)
    if not fail_id:
        return ["### A failure case", "", "Social-WM had no timeout on the final-position test episodes.", ""], None
    name, f = q.failure_figure(eval_dir, fail_id, sim_cfg, fig_dir / "report_failure.png", cfg.figure_dpi)
    written.append(f"figures/{name}")
    return ["### A failure case: Social-WM timeout", "",
            f"The Social-WM timeout with the most steps without an admissible candidate (rule). Episode "
            f"`{fail_id}`: {f['steps']} steps, waited {f['waits']}, wall contact at {f['wall_contact_steps']} "
            f"steps, {f['path_length_m']:.1f} m travelled for a {f['geodesic_m']:.1f} m geodesic, ended "
            f"{f['final_goal_distance_m']:.2f} m from the goal; closest pedestrian "
            f"{_f(f['min_human_distance_m'], 2)} m ({f['n_humans']} pedestrians)"
            + (f"; in wall contact at {100 * f['wall_contact_steps'] / f['steps']:.0f}% of its steps, so this "
               "blockage is the walls', not the pedestrians'." if f['wall_contact_steps'] > 5 * max(f['waits'], 1)
               else "."), "",
            f"![failure case](figures/{name})", ""], fail_id


def timeout_section(root: Path, methods: tuple[str, ...], transfer: bool) -> list[str]:
    """The final-position timeouts of the Social-WM rows by cause (socialwm.report.timeouts), per family."""
    from socialwm.report.timeouts import CAUSE_LABELS, CAUSES, timeout_counts

    rows = []
    for family, base in (("home", "eval"), ("transfer", "eval_transfer")):
        if family == "transfer" and not transfer:
            continue
        for m in ("social_wm", *EXTENSION_ROWS):
            run = root / base / "final_position" / m
            if m in methods and (run / "episodes").is_dir():
                c = timeout_counts(run)
                rows.append([family, LABELS[m], c["episodes"], c["timeouts"], *(c[k] for k in CAUSES)])
    if not rows:
        return []
    return ["### Timeouts by cause", "",
            "Final-position timeouts, classified from the episode logs (the evaluator's pedestrian positions; "
            "docs/metrics.md): a standoff is a stand-still of 20+ steps with a pedestrian within 1.5 m; "
            "'no admissible' is 30%+ of the steps without an admissible candidate and no such standoff.", "",
            md_table(["family", "method", "episodes", "timeouts", *(CAUSE_LABELS[k] for k in CAUSES)], rows), ""]


def episode_videos(eval_dirs: dict[str, Path], methods: tuple[str, ...], eid: str, fail_id: str | None, sim_cfg,
                   cfg: ReportConfig, vid_dir: Path, written: list[str]) -> list[dict]:
    """Up to cfg.videos GIFs: the comparison episode by Social-WM and by A*, the failure case, then the
    other methods on the comparison episode. Returns their facts. GIFs of an earlier report in vid_dir that
    this one does not write are removed, so that the folder holds only what the README links."""
    videos = []
    if cfg.videos:
        videos = _write_videos(eval_dirs, methods, eid, fail_id, sim_cfg, cfg, vid_dir, written)
    keep = {v["file"] for v in videos}
    for old in sorted(Path(vid_dir).glob("*.gif")):
        if old.name not in keep:
            old.unlink()
    return videos


def _write_videos(eval_dirs, methods, eid, fail_id, sim_cfg, cfg: ReportConfig, vid_dir: Path,
                  written: list[str]) -> list[dict]:
    from socialwm.report import qualitative as q

    videos = []
    plan = [("social_wm", eid)] + [("astar", eid)] * ("astar" in methods) + [("social_wm", fail_id)] * bool(fail_id)
    plan += [(m, eid) for m in methods if (m, eid) not in plan]
    for method, e in plan[:cfg.videos]:
        log_ = q.load_log(eval_dirs[method] / "episodes" / f"{e}.npz")
        facts = q.episode_gif(log_, sim_cfg, vid_dir / f"{method}_{e}.gif", f"{LABELS.get(method, method)}: {e} "
                              f"({q.outcome(log_)})", cfg.video_fps, cfg.video_max_frames, cfg.video_size_px,
                              q.COLOURS.get(method, "tab:purple"))
        videos.append({**facts, "method": method, "episode": e, "outcome": q.outcome(log_)})
        written.append(f"videos/{facts['file']}")
    return videos


def latency_groups(inputs: Inputs, home_metrics: dict[str, dict]) -> list[tuple[str, list, bool]]:
    """The latency figure's bar groups: closed loop, the planners ablation, make bench-planner, the paper."""
    def bar(label: str, m: dict) -> tuple[str, float, float | None]:
        lat = m.get("latency_ms") or {}
        return label, lat.get("median") or 0.0, lat.get("p95")

    groups = [(f"ours, closed loop, {inputs.run.get('machine', '?').split(' (')[0]}",
               [bar("Social-WM (CVAE proposer)" if m == "social_wm" else LABELS.get(m, m), mm)
                for m, mm in home_metrics.items()], False)]
    planners = inputs.ablations["planners"]
    if planners:
        groups.append(("ours, planners ablation", [bar(n, r) for n, r in planners["rows"].items()], False))
    if inputs.bench_planner:
        groups.append(("ours, make bench-planner (idle)", [(f"{r.get('planner', 'CVAE')}, {r['threads']} thread(s)",
                                                             r["median_ms"], r.get("p95_ms"))
                                                            for r in inputs.bench_planner["planner"]["rows"]], False))
    eff = paper_numbers()["efficiency"]
    groups.append((f"paper, {eff['device']}", [(n, float(v), None) for n, v in eff["latency_ms"].items()], True))
    return groups


def residual_interval(diagnostic: dict) -> dict | None:
    """Stage 03's residual AUROC interval and its AUROC by cut size, for the report's summary.json."""
    interval = diagnostic.get("auroc_interval")
    if interval is None:
        return None
    return {"auroc": interval["auroc"], "ci95": interval["ci95"], "n_boot": interval["n_boot"],
            "by_deficit": diagnostic.get("auroc_by_deficit")}


# ------------------------------------------------------------------------------------------------
# the whole README
# ------------------------------------------------------------------------------------------------
def build_report(artifacts_root, report_dir, sim_cfg, eval_cfg, cfg: ReportConfig, profile: str, log=None,
                 planner_cfg=None) -> dict:
    """Write report_dir/README.md (+ figures/report_*.png, videos/*.gif); returns a summary with the
    files written (paths relative to report_dir) and the wall seconds."""
    import torch

    from socialwm.report import qualitative as q
    from socialwm.wm.model import load_world_model

    t0 = time.perf_counter()
    root, report_dir = Path(artifacts_root), Path(report_dir)
    fig_dir = report_dir / "figures"
    methods = tuple(eval_cfg.methods)
    transfer = eval_cfg.transfer_episodes > 0
    inputs = read_inputs(root, report_dir, methods)    # first, so that a missing one fails before anything is written
    written: list[str] = []

    torch.set_num_threads(1)
    wm = load_world_model(inputs.wm_path)
    main_lines, main_metrics = main_results_tables(root, methods, transfer)
    main_lines += pedestrian_section(root, methods, sim_cfg.humans.robot_clearance_m)
    main_lines += ["### Learned baselines", ""] + rl_report.readme_lines(root, report_dir, main_metrics["home"])
    held, windows = None, []
    if cfg.qualitative_examples:                       # held-out latents for the nominal-vs-realizable figure
        if log:
            log.info("encoding the val split with the social_wm projector")
        held = q.HeldOut(wm, root / "collect", root / "encode_cache")
        windows = q.pick_blocked_windows(held, cfg.qualitative_examples, sim_cfg.gate.distance_m)
    qual_lines = realizable_section(held, windows, sim_cfg, cfg, fig_dir, written)

    eval_dirs = {m: root / "eval" / "final_position" / m for m in methods}
    anatomy_lines, name = anatomy_section(eval_dirs, sim_cfg, fig_dir / "report_collisions.png", cfg.figure_dpi,
                                          "final-position (home test)")
    written.append(f"figures/{name}")
    lines, eid = comparison_section(eval_dirs, sim_cfg, cfg, fig_dir, written)
    qual_lines += lines
    lines, fail_id = failure_section(eval_dirs["social_wm"], sim_cfg, cfg, fig_dir, written)
    qual_lines += lines + timeout_section(root, methods, transfer)
    videos = episode_videos(eval_dirs, methods, eid, fail_id, sim_cfg, cfg, report_dir / "videos", written)
    lat_name = q.latency_figure(latency_groups(inputs, main_metrics["home"]), fig_dir / "report_latency.png",
                                cfg.figure_dpi)
    written.append(f"figures/{lat_name}")

    lines = readme_lines(profile, root, report_dir, inputs, wm, sim_cfg, planner_cfg, cfg,
                         episode_counts(root, main_metrics, transfer), main_lines, anatomy_lines, qual_lines,
                         lat_name, videos)
    io.write_text(report_dir / "README.md", "\n".join(lines))
    written.insert(0, "README.md")
    seconds = time.perf_counter() - t0
    return {"files": written, "seconds": round(seconds, 2), "comparison_episode": eid, "failure_episode": fail_id,
            "ablations": {k: v is not None for k, v in inputs.ablations.items()}, "videos": videos,
            "residual_auroc_interval": residual_interval(inputs.diagnostic),
            "qualitative_windows": [list(map(int, w)) for w in windows]}


def readme_lines(profile: str, root: Path, report_dir: Path, inputs: Inputs, wm, sim_cfg, planner_cfg,
                 cfg: ReportConfig, episodes: dict, main_lines: list[str], anatomy_lines: list[str],
                 qual_lines: list[str], lat_name: str, videos: list[dict]) -> list[str]:
    """The README's lines, section by section, in the paper's order."""
    fig_dir, abl, eff = report_dir / "figures", inputs.ablations, paper_numbers()["efficiency"]
    lines = [f"# Social-WM, reproduced: report (profile `{profile}`)", "",
             "Generated by stage 09 (`stages/09_report.py`) from this profile's artifacts; every number below is read "
             "from them at run time. The paper's published numbers (from `socialwm/report/paper_numbers.yaml`) are "
             f"always in a separate column group, right of the `{SEP}` column and headed `paper:`. They were measured "
             "in Habitat 3.0 on a different scale, so compare trends, not values.", ""]
    lines += setting_section(profile, inputs.run, inputs.stats, inputs.manifest, wm.describe()["config"],
                             sum(p.numel() for p in wm.parameters()), inputs.cvae, sim_cfg, episodes, inputs.tau,
                             planner_cfg)
    index = [f"- [{title}]({fname})" for fname, title in PER_STAGE_REPORTS if (report_dir / fname).is_file()]
    missing = [title for fname, title in PER_STAGE_REPORTS if not (report_dir / fname).is_file()]
    lines += ["## Per-stage reports", ""] + index + ([f"- not written: {', '.join(missing)}"] if missing else []) + [""]
    lines += ["## Main results (paper Table \"main results\")", ""] + main_lines
    lines += ["### How the collisions happened", ""] + anatomy_lines
    lines += ["## Goal settings (paper Table \"goal settings\")", ""] + goal_table(root, abl["goals"])
    lines += image_diag.readme_lines(root)
    lines += ["## Planners (paper Table \"planners\")", ""] + planners_table(root, abl["planners"])
    lines += ["## Realizable-action learning (paper Table \"realizable-action learning\")", ""] + \
        realizable_table(root, abl["realizable_id"], inputs.diagnostic)
    lines += ["## Residual diagnostic (paper Table \"residual\")", ""] + residual_table(inputs.diagnostic)
    lines += ["## Latent representation (paper Table \"latent representation\")", ""] + \
        latent_table(root, abl["latent"])
    lines += ["## Latency", "",
              "Per planning step, observation encoding included. Closed loop: measured inside the evaluation workers "
              f"(one thread each, all cores busy). Hatched: the paper's ({eff['device']} GPU), "
              "not comparable hardware.", "",
              f"![latency](figures/{lat_name})", ""]
    lines += ["## Qualitative results", ""] + qual_lines
    if videos:
        lines += ["## Videos", "", "Top-down replays of the episode logs (robot disc and heading, path so far, "
                  f"pedestrians with their {sim_cfg.episode.collision_dist_m} m collision circles, goal star); up to "
                  f"{cfg.video_max_frames} frames at {cfg.video_fps} fps, longer episodes subsampled.", ""]
        lines += [f"- {LABELS.get(v['method'], v['method'])}, `{v['episode']}` ({v['outcome']}, {v['steps']} steps): "
                  f"![{v['method']} {v['episode']}](videos/{v['file']})" for v in videos] + [""]
    figs = [f"- [{title}](figures/{fname})" for fname, title in EXISTING_FIGURES if (fig_dir / fname).is_file()]
    if figs:
        lines += ["## More figures (written by the earlier stages)", ""] + figs + [""]
    return lines
