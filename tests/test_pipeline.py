"""The stage chain on the `test` profile, through the Makefile, as a user runs it."""
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import yaml
from conftest import make

ROOT = Path(__file__).resolve().parent.parent


def test_chain_writes_the_contracted_artifacts(chain):
    tmp, _, _ = chain
    a, r = tmp / "artifacts" / "test", tmp / "reports" / "test"
    stats = json.loads((a / "collect" / "stats.json").read_text())
    assert {"episodes", "transitions", "blocked_fraction", "scenes"} <= set(stats)
    assert stats["episodes"] == 10 and stats["transitions"] > 0
    assert 0.0 <= stats["blocked_fraction"] <= 1.0
    manifest = json.loads((a / "encode_cache" / "manifest.json").read_text())
    assert {"encoder", "weights", "frames", "tokens", "dim", "dtype", "image_size"} <= set(manifest)
    assert manifest["frames"] == stats["transitions"] + stats["episodes"]  # T+1 frames per episode
    assert len(manifest["weights"]["sha256"]) == 64
    run = json.loads((r / "run.json").read_text())
    assert {"git_commit", "profile", "machine", "stages", "started", "finished"} <= set(run)
    assert {"collect", "encode_cache", "train_wm"} <= set(run["stages"])
    diag = json.loads((a / "train_wm" / "diagnostic.json").read_text())
    assert {"auroc", "resid_blocked_mean", "resid_free_mean", "id_mae_free", "n_transitions", "n_episodes"} <= set(diag)
    assert set(diag["auroc"]) == {"all", "easy", "hard"}
    assert (a / "train_wm" / "social_wm" / "model.pt").exists() and (a / "train_wm" / "latent_wm" / "model.pt").exists()
    assert "figures/wm_roc.png" in (r / "wm.md").read_text()
    ped = diag["pedestrians"]                                     # the pedestrian probe (socialwm.wm.pedestrians)
    assert set(ped["groups"]) == {"in_view", "beside", "behind"} and ped["train_frames"] > 0 and ped["val_frames"] > 0
    other = json.loads((a / "train_wm" / "latent_wm" / "diagnostic.json").read_text())["pedestrians"]
    assert other["train_frames"] == ped["train_frames"] and other["val_frames"] == ped["val_frames"]   # same frames
    assert "What the latents hold of pedestrians" in (r / "wm.md").read_text()
    cvae = json.loads((a / "train_cvae" / "summary.json").read_text())
    assert {"recon_l1_physical", "diversity_pairwise_l2", "best_of_k_l1", "min_ade_m", "k", "val_l1"} <= set(cvae)
    assert (a / "train_cvae" / "model.pt").exists() and "figures/cvae_samples.png" in (r / "cvae.md").read_text()
    report = (r / "collect.md").read_text()
    assert "blocked fraction" in report and "figures/collect_frames.png" in report
    assert (r / "figures" / "collect_frames.png").stat().st_size > 0
    rates = {"episodes", "SR", "SPL", "PSC", "H-Coll", "timeout", "ci95", "latency_ms"}
    for goal, methods in (("final_position", ("social_wm", "astar", "orca")), ("position_subgoal", ("social_wm",)),
                          ("image_subgoal", ("social_wm",)), ("final_image", ("social_wm",))):
        for method in methods:
            out = a / "eval" / goal / method
            metrics = json.loads((out / "metrics.json").read_text())
            assert rates <= set(metrics) and set(metrics["ci95"]) >= {"SR", "SPL", "PSC", "H-Coll"}
            assert {"median", "p95"} <= set(metrics["latency_ms"])
            n = 2 if "image" in goal else 3                     # eval.image_episodes: 2 of the 3
            assert len(list((out / "episodes").glob("*.npz"))) == metrics["episodes"] == n
        assert f"figures/eval_{goal}_topdown.png" in (r / f"eval_{goal}.md").read_text()
    assert json.loads((a / "eval_transfer" / "final_position" / "orca" / "metrics.json").read_text())["episodes"] == 2
    assert "tau" in json.loads((a / "eval" / "planner_calibration.json").read_text())
    rows = {"goals": {"Final Image", "Image Subgoal", "Final Position", "Position Subgoal"},
            "planners": {"MPC", "CVAE", "Diffusion Policy"},
            "realizable_id": {"Latent WM", "+ Realizable ID", "Social-WM"}}
    for name, names in rows.items():
        table = json.loads((a / "ablations" / f"{name}.json").read_text())
        assert set(table) == names and all(rates <= set(m) for m in table.values())
        n = "2 (image goals) / 3 (position goals)" if name == "goals" else 2  # planners, realizable_id: image_subgoal
        assert json.loads((a / "ablations" / f"{name}.meta.json").read_text())["episodes"] == n
    planners = json.loads((a / "ablations" / "planners.json").read_text())
    stage06 = json.loads((a / "eval" / "image_subgoal" / "social_wm" / "metrics.json").read_text())
    assert planners["CVAE"]["run_hash"] == stage06["run_hash"] and planners["CVAE"]["SR"] == stage06["SR"]
    realizable = json.loads((a / "ablations" / "realizable_id.json").read_text())
    assert realizable["Social-WM"]["run_hash"] == planners["MPC"]["run_hash"]       # one run, reused
    latent = json.loads((a / "ablations" / "latent.json").read_text())
    assert {"LeWM-CLS", "LeWM-Patch"} <= set(latent)
    assert all({"R2_x", "R2_y", "R2_yaw", "err_at_min_m", "regret_m"} <= set(m) for m in latent.values())
    assert "Diffusion Policy" in (r / "ablations.md").read_text()
    readme = (r / "README.md").read_text()
    assert "paper" in readme.lower() and "ablations.md" in readme


def test_the_admission_ablation_runs_on_demand_on_a_finished_chain(chain, tmp_path):
    """`make ablation NAME=admission` (not in the default ablations.run) on a copy of the finished chain: stage 08
    only, the params row is stage 06's run, the others swap tau or the fallback, and ablations.md shows them."""
    tmp, _, _ = chain
    for sub in ("artifacts", "reports"):
        shutil.copytree(tmp / sub, tmp_path / sub)          # copy2 keeps the mtimes: nothing is out of date
    a = tmp_path / "artifacts" / "test"
    assert not (a / "ablations" / "admission.json").exists()
    proc = make("ablation", "NAME=admission", "PROFILE=test", f"ARTIFACTS={tmp_path / 'artifacts'}",
                f"REPORTS={tmp_path / 'reports'}")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert "stages/08_ablations.py" in proc.stdout and "stages/06_eval_position.py" not in proc.stdout
    rows = json.loads((a / "ablations" / "admission.json").read_text())
    assert set(rows) == {"Youden's point (params)", "blocked recall 0.9", "free quantile 0.9",   # test: youden
                         "every candidate admitted", "fallback: least residual"}
    stage06 = json.loads((a / "eval" / "final_position" / "social_wm" / "metrics.json").read_text())
    calibration = json.loads((a / "eval" / "planner_calibration.json").read_text())
    own = rows["Youden's point (params)"]
    assert own["run_hash"] == stage06["run_hash"] and own["SR"] == stage06["SR"] and own["tau"] == calibration["tau"]
    for name, m in rows.items():                  # a row is its own run unless it plays the params row's tau
        same = m["tau"] == own["tau"] and m["fallback"] == own["fallback"]
        assert (m["run_hash"] == own["run_hash"]) == same, name
    assert rows["every candidate admitted"]["fallback_rate"] == 0.0 and rows["every candidate admitted"]["tau"] is None
    assert abs(rows["free quantile 0.9"]["reject_free"] - 0.1) < 0.03
    assert rows["fallback: least residual"]["tau"] == own["tau"]
    assert all(m["episodes"] == 3 and "steps_per_m" in m for m in rows.values())
    report = (tmp_path / "reports" / "test" / "ablations.md").read_text()
    assert "every candidate admitted" in report and "fallback: least residual" in report


def test_the_yield_ablation_runs_on_demand_and_pairs_each_move_with_the_params_row(chain, tmp_path):
    """`make ablation NAME=yield` on a copy of the finished chain: Social-WM+ with each yield move, the params row
    is stage 06's run, the other move and the params' move with its depth guard or its give-way toggled their own,
    with paired differences over the same episodes; ablations.md shows it."""
    tmp, _, _ = chain
    for sub in ("artifacts", "reports"):
        shutil.copytree(tmp / sub, tmp_path / sub)
    a = tmp_path / "artifacts" / "test"
    proc = make("ablation", "NAME=yield", "PROFILE=test", f"ARTIFACTS={tmp_path / 'artifacts'}",
                f"REPORTS={tmp_path / 'reports'}")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    rows = json.loads((a / "ablations" / "yield.json").read_text())
    assert set(rows) == {"back-off primitives (params)", "turn and walk", "back-off primitives, no depth guard",
                         "back-off primitives, gives way at 1 m"}
    stage06 = json.loads((a / "eval" / "final_position" / "social_wm_plus" / "metrics.json").read_text())
    own, other = rows["back-off primitives (params)"], rows["turn and walk"]
    assert own["run_hash"] == stage06["run_hash"] and own["SR"] == stage06["SR"] and "paired" not in own
    assert other["run_hash"] != own["run_hash"] and other["yield_move"] == "turn_and_walk"
    assert other["backoff_steps"] >= 12 and own["backoff_steps"] == 6
    unguarded = rows["back-off primitives, no depth guard"]             # the test profile's params guard
    assert own["depth_guard"] and not unguarded["depth_guard"] and unguarded["run_hash"] != own["run_hash"]
    giving = rows["back-off primitives, gives way at 1 m"]               # the test profile's params stand
    assert own["personal_space_m"] == 0 and giving["personal_space_m"] == 1.0 and giving["run_hash"] != own["run_hash"]
    for key, d in other["paired"].items():
        assert key in ("SR", "H-Coll", "PSC") and d["episodes"] == 3 and d["ci95"][0] <= d["diff"] <= d["ci95"][1]
    report = (tmp_path / "reports" / "test" / "ablations.md").read_text()
    assert "How Social-WM+ yields" in report and "turn and walk" in report and "no depth guard" in report
    assert "gives way at 1 m" in report


def test_up_to_date_chain_reruns_nothing(chain):
    _, args, _ = chain
    again = make(*args)
    assert again.returncode == 0, again.stderr
    assert "stages/0" not in again.stdout, again.stdout


def test_an_eval_setting_reruns_the_eval_stages_only(chain, tmp_path):
    _, args, _ = chain
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw["profiles"]["test"]["eval"]["plot_episodes"] = 1      # changes the reports, not the episodes
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(raw))
    edited = make(*args, f"PARAMS={params}")
    assert edited.returncode == 0, edited.stdout[-2000:] + edited.stderr[-2000:]
    stages = ("01_collect", "02_encode_cache", "03_train_wm", "04_train_cvae", "05_train_rl", "06_eval_position",
              "07_eval_image", "08_ablations", "09_report")
    ran = [s for s in stages if f"stages/{s}.py" in edited.stdout]
    assert ran == ["06_eval_position", "07_eval_image", "08_ablations", "09_report"], edited.stdout


def test_editing_one_section_reruns_its_stage_and_downstream_only(chain, tmp_path):
    tmp, args, _ = chain
    raw = yaml.safe_load((ROOT / "params.yaml").read_text())
    raw["profiles"]["test"]["encoder"]["tokens"] = 4  # the test world model pools to M=4 too
    params = tmp_path / "params.yaml"
    params.write_text(yaml.safe_dump(raw))
    edited = make(*[a if a != "all" else "train_wm" for a in args], f"PARAMS={params}")
    assert edited.returncode == 0, edited.stdout[-2000:] + edited.stderr[-2000:]
    assert "stages/01_collect.py" not in edited.stdout
    assert "stages/02_encode_cache.py" in edited.stdout
    assert "stages/03_train_wm.py" in edited.stdout  # its input changed
    manifest = json.loads((tmp / "artifacts" / "test" / "encode_cache" / "manifest.json").read_text())
    assert manifest["tokens"] == 4


def test_make_eval_rejects_an_unknown_goal():
    proc = make("eval", "GOAL=final_pose", "PROFILE=test")
    assert proc.returncode != 0 and "GOAL must be one of" in proc.stdout + proc.stderr


def test_make_ablation_rejects_an_unknown_name():
    proc = make("ablation", "NAME=planner", "PROFILE=test")
    assert proc.returncode != 0 and "NAME must be one of" in proc.stdout + proc.stderr


def test_a_missing_input_is_one_line_naming_the_file(tmp_path):
    proc = subprocess.run([sys.executable, str(ROOT / "stages" / "02_encode_cache.py"), "--profile", "test",
                           "--artifacts", str(tmp_path / "a"), "--reports", str(tmp_path / "r")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "shards.json" in lines[0], proc.stderr


def test_collection_resumes_after_an_interruption(tmp_path):
    from socialwm.collect import collect
    from socialwm.config import load_params

    params = load_params(ROOT / "params.yaml", "test")
    sim_cfg, cfg = params["sim"], params["collect"]
    first = collect(sim_cfg, cfg, tmp_path, progress=False)
    shards = sorted((tmp_path / "shards").glob("shard_*.npz"))
    assert len(shards) == len(first) >= 2
    keep = shards[0].stat().st_mtime_ns
    with np.load(shards[1]) as z:
        before = {k: z[k].copy() for k in ("robot", "nominal", "blocked", "frames_jpeg")}
    shards[1].unlink()                                     # the shard being written when killed
    (tmp_path / "shards" / ".shard_00001.npz.tmp-x.npz").write_bytes(b"half")  # a torn temp file
    second = collect(sim_cfg, cfg, tmp_path, progress=False)
    assert shards[0].stat().st_mtime_ns == keep           # finished shards are kept, not redone
    with np.load(shards[1]) as z:                          # the lost one is redone identically
        for k, v in before.items():
            np.testing.assert_array_equal(z[k], v)
    assert [e["transitions"] for e in second] == [e["transitions"] for e in first]


def test_run_json_starts_at_the_first_stage_of_this_run_not_a_committed_one(tmp_path):
    from socialwm.pipeline import _update_run_json

    (tmp_path / "run.json").write_text(json.dumps({"started": "2020-01-01T00:00:00+00:00",
                                                   "stages": {"collect": 90.0, "report": 12.0}}))
    _update_run_json(tmp_path, "default", "collect", 100.0, "2026-12-13T10:00:00+00:00")
    _update_run_json(tmp_path, "default", "encode_cache", 400.0, "2026-12-13T10:02:00+00:00")
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["started"] == "2026-12-13T10:00:00+00:00"
    assert run["stages"] == {"collect": 100.0, "report": 12.0, "encode_cache": 400.0}  # report: its last run
    assert set(run["stage_started"]) == {"collect", "encode_cache"}


def test_a_stage_reads_only_the_params_sections_of_its_stamp():
    import pytest

    from socialwm.config import ParamsError, load_params
    from socialwm.pipeline import StageParams

    view = StageParams("encode_cache", load_params(ROOT / "params.yaml", "test"))
    assert set(view) == {"encoder", "encode_cache"} and "sim" not in view
    assert view["encoder"].name
    with pytest.raises(ParamsError, match=r"stage 'encode_cache' reads params section 'sim'"):
        view["sim"]


def makefile_var(name: str) -> list[str]:
    line = next(ln for ln in (ROOT / "Makefile").read_text().splitlines() if ln.startswith(f"{name} ") or
                ln.startswith(f"{name}:"))
    return line.split("=" if ":=" in line else ":", 1)[1].split()


def test_the_makefile_and_the_stage_scripts_follow_the_stage_registry():
    from socialwm.sections import STAGE_SECTIONS, stage_script

    makefile = (ROOT / "Makefile").read_text()
    assert makefile_var("all") == list(STAGE_SECTIONS)
    scripts = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "stages").glob("*.py"))
    assert scripts == sorted(stage_script(name) for name in STAGE_SECTIONS)
    for name in STAGE_SECTIONS:
        assert f"\t$(PY) {stage_script(name)} $(STAGE_ARGS)\n" in makefile and f"\n{name}: $(" in makefile, name
        assert f"$(ST)/{name}.params.json" in makefile, name
        assert f'pipeline.stage("{name}"' in (ROOT / stage_script(name)).read_text(), name


def test_the_makefile_lists_the_goal_settings_and_ablations_of_the_registries():
    from socialwm.ablations import ABLATIONS
    from socialwm.eval.goals import GOALS, SETTINGS
    from socialwm.sections import STAGE_SECTIONS, stage_script

    assert makefile_var("GOALS") == list(GOALS) and makefile_var("ABLATIONS") == list(ABLATIONS)
    for goal in SETTINGS:
        assert goal.stage in STAGE_SECTIONS
        assert f"stages/{makefile_var(f'EVAL_STAGE_{goal.name}')[0]}.py" == stage_script(goal.stage)


def test_run_json_forgets_stages_no_longer_in_the_pipeline(tmp_path):
    from socialwm.pipeline import _update_run_json

    (tmp_path / "run.json").write_text(json.dumps({"stages": {"collect": 90.0, "old_stage": 12.0},
                                                   "stage_commits": {"old_stage": "abc"}}))
    _update_run_json(tmp_path, "default", "collect", 100.0, "2026-12-13T10:00:00+00:00")
    run = json.loads((tmp_path / "run.json").read_text())
    assert run["stages"] == {"collect": 100.0} and set(run["stage_commits"]) == {"collect"}
