"""Stage 09's README, on the test profile's artifacts: our numbers are the artifacts' numbers, the paper's
sit in their own column group, missing ablations say "not run", present ones render, and a missing
required artifact is one clear error.

Artifacts: the session's test-profile chain (the `chain` fixture of tests/conftest.py, shared with
test_pipeline). The artifacts are only read; the report is written into tmp_path.
"""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from socialwm.config import load_params
from socialwm.errors import ArtifactError
from socialwm.report.collisions import collision_of
from socialwm.report.config import ReportConfig
from socialwm.report.eval import LABELS
from socialwm.report.paper import paper_numbers
from socialwm.report.readme import SEP, build_report

ROOT = Path(__file__).resolve().parent.parent
PARAMS = load_params(ROOT / "params.yaml", "test")
NEEDED = ("collect/stats.json", "encode_cache/manifest.json", "train_wm/diagnostic.json", "train_wm/social_wm/model.pt",
          "train_cvae/summary.json", "eval/final_position/social_wm/metrics.json",
          "eval/final_image/social_wm/metrics.json", "eval/image_subgoal/social_wm/metrics.json",
          "eval/position_subgoal/social_wm/metrics.json",
          "eval_transfer/final_position/social_wm/metrics.json")
FAST = ReportConfig(videos=1, video_max_frames=12, video_size_px=160, figure_dpi=50, qualitative_examples=1)
BARE = ReportConfig(videos=0, qualitative_examples=0, figure_dpi=40)


@pytest.fixture(scope="module")
def tree(chain):
    """(artifacts root, reports dir) of the session's test-profile chain (tests/conftest.py)."""
    tmp, _, _ = chain
    return tmp / "artifacts" / "test", tmp / "reports" / "test"


def linked_root(src: Path, dst: Path, skip: tuple[str, ...] = ()) -> Path:
    """An artifacts root of symlinks to src's stage folders (so tests can add or hide files)."""
    dst.mkdir(parents=True)
    for child in src.iterdir():
        if child.name not in skip:
            (dst / child.name).symlink_to(child.resolve())
    return dst


def fresh_reports(rep: Path, dst: Path) -> Path:
    shutil.copytree(rep, dst, ignore=shutil.ignore_patterns("README.md", "videos"))
    return dst


def build(root: Path, report_dir: Path, cfg: ReportConfig) -> str:
    build_report(root, report_dir, PARAMS["sim"], PARAMS["eval"], cfg, "test")
    return (report_dir / "README.md").read_text()


def tables(text: str, sep_only: bool = True) -> dict[str, list[list[str]]]:
    """{the heading above it: rows (header first) of cells} for every markdown table with a `‖` column
    (every table when not sep_only)."""
    out, heading, rows = {}, None, []
    for line in text.splitlines() + [""]:
        if line.startswith("#"):
            heading = line.lstrip("# ").strip()
        if line.startswith("|"):
            if not line.startswith("|---"):
                rows.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif rows:
            if SEP in rows[0] or not sep_only:
                out[heading] = rows
            rows = []
    return out


def row(table: list[list[str]], name: str) -> dict[str, str]:
    header = table[0]
    for r in table[1:]:
        if r[0] == name:
            return dict(zip(header, r))
    raise AssertionError(f"no row {name!r} in {[r[0] for r in table[1:]]}")


def expected_rate(metrics: dict, key: str) -> str:
    lo, hi = metrics["ci95"][key]
    return f"{100 * metrics[key]:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


@pytest.fixture(scope="module")
def readme(tree, tmp_path_factory):
    art, rep = tree
    out = fresh_reports(rep, tmp_path_factory.mktemp("report") / "reports")
    (out / "videos").mkdir()
    (out / "videos" / "social_wm_an-earlier-report.gif").write_bytes(b"GIF89a")   # must not survive the build
    return build(art, out, FAST), out


def test_the_tables_hold_the_numbers_of_the_metrics_files(tree, readme):
    art, _ = tree
    text, _ = readme
    tabs = tables(text)
    home = tabs["Home family (stands for Social-HM3D; test split)"]
    transfer = tabs["Zero-shot transfer family (stands for Social-MP3D; never trained on)"]
    labels = {"social_wm": "Social-WM", "astar": "A*", "orca": "ORCA",
              "ppo_pointnav": "PPO point-nav (ours; paper row: Habitat-official)",
              "falcon": "Falcon (ours; paper row: Falcon)", "navthinker": "NavThinker (ours; paper row: NavThinker)",
              "social_wm_plus": "Social-WM+ (ours)"}
    assert {"ppo_pointnav", "falcon", "navthinker", "social_wm_plus"} <= set(PARAMS["eval"].methods)
    for method in PARAMS["eval"].methods:
        for table, base in ((home, "eval"), (transfer, "eval_transfer")):
            m = json.loads((art / base / "final_position" / method / "metrics.json").read_text())
            r = row(table, labels[method])
            assert r["episodes"] == str(m["episodes"])
            for key in ("SR", "SPL", "PSC", "H-Coll", "timeout"):
                assert r[f"{key} %"] == expected_rate(m, key), (method, base, key)
    goals = tabs['Goal settings (paper Table "goal settings")']
    for goal, name in (("final_image", "Final Image"), ("image_subgoal", "Image Subgoal"),
                       ("final_position", "Final Position"), ("position_subgoal", "Position Subgoal")):
        m = json.loads((art / "eval" / goal / "social_wm" / "metrics.json").read_text())
        assert row(goals, name)["SR %"] == expected_rate(m, "SR")
        assert row(goals, name)["H-Coll %"] == expected_rate(m, "H-Coll")
    diag = json.loads((art / "train_wm" / "diagnostic.json").read_text())
    res = row(tabs['Residual diagnostic (paper Table "residual")'], "All")
    assert res["AUROC"].startswith(f"{diag['auroc']['all']:.3f}")


def test_the_pedestrian_table_sets_both_behaviours_of_every_method_side_by_side(tree, readme):
    art, _ = tree
    text, _ = readme
    table = tables(text, sep_only=False)["Pedestrian behaviour"]
    for method in PARAMS["eval"].methods:
        base = json.loads((art / "eval" / "final_position" / method / "metrics.json").read_text())
        off = json.loads((art / "eval_clearance_off" / "final_position" / method / "metrics.json").read_text())
        r = row(table, LABELS[method])
        assert r["H-Coll %"] == expected_rate(base, "H-Coll") and r["SR %"] == expected_rate(base, "SR")
        assert r["H-Coll % (clearance 0)"] == expected_rate(off, "H-Coll")
        assert r["SR % (clearance 0)"] == expected_rate(off, "SR")


def test_timeouts_by_cause_add_up_to_the_timeouts_of_each_social_wm_row(tree, readme):
    from socialwm.report.timeouts import CAUSE_LABELS

    art, _ = tree
    text, _ = readme
    table = tables(text, sep_only=False)["Timeouts by cause"]
    assert len(table) > 1
    for r in (dict(zip(table[0], cells)) for cells in table[1:]):
        assert int(r["timeouts"]) == sum(int(r[label]) for label in CAUSE_LABELS.values())
        method = {"Social-WM": "social_wm", "Social-WM+ (ours)": "social_wm_plus"}[r["method"]]
        base = "eval" if r["family"] == "home" else "eval_transfer"
        m = json.loads((art / base / "final_position" / method / "metrics.json").read_text())
        assert int(r["timeouts"]) == round(m["timeout"] * m["episodes"])


def test_the_papers_numbers_sit_in_their_own_column_group(readme):
    text, _ = readme
    tabs = tables(text)
    pn = paper_numbers()
    home = tabs["Home family (stands for Social-HM3D; test split)"]
    r = row(home, "Social-WM")
    assert r["paper: SR %"] == f"{pn['main_results']['social_hm3d']['social_wm'][0]:.2f}"
    assert r["paper: H-Coll %"] == f"{pn['main_results']['social_hm3d']['social_wm'][3]:.2f}"
    for heading, table in tabs.items():
        sep = table[0].index(SEP)
        assert all(h.startswith("paper: ") for h in table[0][sep + 1:]), heading
        assert not any(h.startswith("paper") for h in table[0][:sep]), heading
        for cells in table[1:]:
            assert cells[sep] == SEP
    paper_values = {f"{v:.2f}" for v in pn["main_results"]["social_hm3d"]["social_wm"]}
    ours = [c for cells in home[1:] for c in cells[:home[0].index(SEP)]]
    assert not paper_values & set(ours)


def test_missing_ablations_render_as_not_run(tree, tmp_path):
    art, rep = tree
    root = linked_root(art, tmp_path / "artifacts" / "test", skip=("ablations",))
    text = build(root, fresh_reports(rep, tmp_path / "reports"), BARE)
    tabs = tables(text)
    for heading, name in (('Planners (paper Table "planners")', "MPC"),
                          ('Realizable-action learning (paper Table "realizable-action learning")', "Social-WM"),
                          ('Latent representation (paper Table "latent representation")', "DINOv2-Patch")):
        assert "not run" in row(tabs[heading], name).values(), heading
    assert text.count("make ablations") >= 3


def test_the_figures_and_videos_are_written_and_linked(readme):
    text, out = readme
    for name in ("report_closed_loop.png", "report_latency.png", "report_collisions.png"):
        assert (out / "figures" / name).stat().st_size > 0 and f"figures/{name}" in text
    gifs = list((out / "videos").glob("*.gif"))          # an earlier report's GIF is gone
    assert len(gifs) == 1 and f"videos/{gifs[0].name}" in text
    assert "(collect.md)" in text and "(wm.md)" in text


def test_the_chains_ablations_fill_their_tables(tree, readme):
    art, _ = tree
    text, _ = readme
    tabs = tables(text)
    planners = json.loads((art / "ablations" / "planners.json").read_text())
    for name, m in planners.items():
        assert row(tabs['Planners (paper Table "planners")'], name)["SR %"].startswith(f"{100 * m['SR']:.1f}")


def test_ablation_files_render_in_their_tables(tree, tmp_path):
    art, rep = tree
    root = linked_root(art, tmp_path / "artifacts" / "test", skip=("ablations",))
    abl = root / "ablations"
    abl.mkdir()

    def rates(sr):
        return {"episodes": 7, "SR": sr, "SPL": 0.1, "PSC": 0.9, "H-Coll": 0.2, "timeout": 0.3,
                "ci95": {k: [0.0, 1.0] for k in ("SR", "SPL", "PSC", "H-Coll", "timeout")},
                "latency_ms": {"median": 12.5, "p95": 20.0}}
    (abl / "planners.json").write_text(json.dumps({"MPC": rates(0.11), "CVAE": rates(0.22),
                                                   "Diffusion Policy": rates(0.33)}))
    (abl / "planners.meta.json").write_text(json.dumps({"goal": "image_subgoal", "episodes": 7,
                                                        "settings": {"mpc_iters": 3}, "notes": ["a fake note"]}))
    (abl / "realizable_id.json").write_text(json.dumps({"Latent WM": rates(0.44), "+ Realizable ID": rates(0.55),
                                                        "Social-WM": rates(0.66)}))
    (abl / "goals.json").write_text(json.dumps({n: rates(0.77) for n in ("Final Image", "Image Subgoal",
                                                                         "Final Position", "Position Subgoal")}))
    lat = {"R2_x": 0.5, "R2_y": 0.25, "R2_yaw": 0.75, "err_at_min_m": 0.4, "regret_m": 0.1,
           "ci95": {"R2_x": [0.4, 0.6]}, "n_pairs": 10, "n_goals": 3}
    spread = {"err_at_min_median_m": 0.25, "far_pick_share": 0.15, "far_pick_mean_m": 0.28, "far_pick_m": 1.0}
    (abl / "latent.json").write_text(json.dumps({"EfficientNet-Lite0-Patch": dict(lat, **spread), "LeWM-CLS": lat}))
    text = build(root, fresh_reports(rep, tmp_path / "reports"), BARE)
    tabs = tables(text)
    plan = row(tabs['Planners (paper Table "planners")'], "Diffusion Policy")
    assert plan["SR %"] == "33.0 [0.0, 100.0]" and plan["latency ms (median / p95)"] == "12.5 / 20.0"
    assert plan["paper: latency ms"] == "126"
    assert "a fake note" in text and "mpc_iters = 3" in text
    assert row(tabs['Realizable-action learning (paper Table "realizable-action learning")'],
               "+ Realizable ID")["SR %"] == "55.0 [0.0, 100.0]"
    assert row(tabs['Goal settings (paper Table "goal settings")'], "Final Position")["SR %"] == "77.0 [0.0, 100.0]"
    latent = tabs['Latent representation (paper Table "latent representation")']
    eff = row(latent, "EfficientNet-Lite0-Patch")
    assert eff["R²_x"] == "0.50 [0.40, 0.60]" and eff["Err@Min m"] == "0.400" and eff["paper: R²_x"] == "-"
    assert row(latent, "DINOv2-Patch")["R²_x"] == "not run"      # the paper's row we did not measure
    # what makes up Err@Min, for the row that has it (LeWM-CLS's entry is an older file's: none)
    assert "EfficientNet-Lite0-Patch median 0.25 m, 15% over 1 m adding 0.28 m." in text
    assert "LeWM-CLS median" not in text
    assert "ablations/planners.json` does not exist" not in text


def test_a_missing_required_artifact_is_one_clear_error(tree, tmp_path):
    art, rep = tree
    root = linked_root(art, tmp_path / "artifacts" / "test", skip=("train_wm",))
    (root / "train_wm").mkdir()
    (root / "train_wm" / "social_wm").symlink_to((art / "train_wm" / "social_wm").resolve())
    out = fresh_reports(rep, tmp_path / "reports")
    with pytest.raises(ArtifactError) as err:
        build(root, out, BARE)
    message = str(err.value)
    assert "diagnostic.json" in message and "make train_wm" in message and "\n" not in message
    assert not (out / "README.md").exists()


def test_the_residual_interval_and_cut_size_table_are_stage_03s(tree, readme):
    art, _ = tree
    text, _ = readme
    d = json.loads((art / "train_wm" / "diagnostic.json").read_text())
    interval, by_cut = d["auroc_interval"], d["auroc_by_deficit"]
    assert interval["auroc"] == d["auroc"]["all"] and interval["n_boot"] == PARAMS["train_wm"].diag_bootstrap
    lo, hi = interval["ci95"]
    assert row(tables(text)['Residual diagnostic (paper Table "residual")'], "All")["AUROC"] == \
        f"{d['auroc']['all']:.3f} [{lo:.3f}, {hi:.3f}]"
    assert sum(r["n_blocked"] for r in by_cut) == round(d["blocked_fraction"]["all"] * d["n_transitions"])


def test_the_collision_anatomy_counts_the_metrics_collisions(tree, readme):
    art, _ = tree
    text, _ = readme
    lines = text.split("### How the collisions happened", 1)[1].splitlines()
    first = next(i for i, ln in enumerate(lines) if ln.startswith("|"))
    block = lines[first:first + next(i for i, ln in enumerate(lines[first:]) if not ln.startswith("|"))]
    cells = [[c.strip() for c in ln.strip().strip("|").split("|")] for ln in block if not ln.startswith("|---")]
    got = {r[0]: r for r in cells[1:]}
    for method in PARAMS["eval"].methods:
        m = json.loads((art / "eval" / "final_position" / method / "metrics.json").read_text())
        n = round(m["H-Coll"] * m["episodes"])
        r = got[LABELS[method]]
        assert r[1] == str(m["episodes"]) and r[2].split()[0] == str(n), (method, r)
        assert int(r[3].split()[0]) + int(r[4].split()[0]) == n


def _log(robot, humans, collided=True):
    robot, humans = np.asarray(robot, float), np.asarray(humans, float)
    actions = np.diff(robot, axis=0)          # body frame = world frame here: yaw 0 throughout
    return {"robot": robot, "humans": humans, "actions": actions, "env_collision": np.array(collided),
            "episode_id": np.array("synthetic")}


def test_a_robot_driving_into_a_standing_pedestrian_closes_the_gap_itself():
    steps = np.arange(6)
    robot = np.stack([0.25 * steps, 0 * steps, 0 * steps], axis=1)             # 0.25 m per step along +x
    humans = np.tile([[[1.75, 0.0]]], (6, 1, 1))                               # stands ahead
    c = collision_of(_log(robot, humans), hfov_deg=90)
    assert c.moving and c.in_view and abs(c.bearing_deg) < 1 and c.robot_share > 0.99
    assert c.rel_xy[0] == pytest.approx(0.5) and c.step == 5


def test_a_pedestrian_walking_into_a_standing_robot_from_behind():
    robot = np.zeros((6, 3))
    humans = np.array([[[-2.0 + 0.3 * k, 0.1]] for k in range(6)])             # comes from behind
    c = collision_of(_log(robot, humans), hfov_deg=90)
    assert not c.moving and not c.in_view and abs(c.bearing_deg) > 160 and c.robot_share < 0.01
    assert collision_of(_log(robot, humans, collided=False), hfov_deg=90) is None


def test_the_learned_baselines_section_states_the_claims_with_intervals(readme):
    text, out = readme
    section = text.split("### Learned baselines", 1)[1].split("\n### ", 1)[0]
    for name in ("PPO point-nav (ours)", "Falcon (ours)", "NavThinker (ours)"):
        assert "Social-WM's H-Coll" in section and f"{name}'s" in section, name
    assert "Falcon's reward and auxiliary tasks" in section and "plain PPO's" in section
    assert section.count("paired difference") == 4 and section.count("[") >= 8
    assert "figures/train_rl_curves.png" in section and (out / "figures" / "train_rl_curves.png").is_file()
