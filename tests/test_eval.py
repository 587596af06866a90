"""The episode runner and the evaluation files (docs/artifacts.md), on the tiny test profile."""
import json

import numpy as np
import pytest

from socialwm.config import load_params
from socialwm.eval.episodes import eval_sim_config, load_or_make_episode_set
from socialwm.eval.runner import MethodSpec, evaluate
from socialwm.metrics import metrics_from_npz

PARAMS = load_params("params.yaml", "test")


@pytest.fixture(scope="module")
def episodes(tmp_path_factory):
    path = tmp_path_factory.mktemp("eval") / "episodes_home.json"
    return load_or_make_episode_set(path, PARAMS["sim"], "home", 4, seed=0), path


def test_the_episode_set_is_fixed_and_replayable(episodes):
    eps, path = episodes
    again = load_or_make_episode_set(path, PARAMS["sim"], "home", 4, seed=0)
    assert again == eps and len({e["episode_id"] for e in eps}) == 4
    assert json.loads(path.read_text())["split"] == "test"


@pytest.mark.parametrize("method", ["astar", "orca"])
def test_metrics_recomputed_from_the_logs_match_the_env(method, episodes, tmp_path):
    eps, _ = episodes
    sim = eval_sim_config(PARAMS["sim"], "home")
    metrics = evaluate(MethodSpec(method), sim, eps, "final_position", tmp_path, workers=1, progress=False,
                       thresholds={"max_steps": sim.episode.max_steps})
    assert metrics["episodes"] == len(eps) and metrics["method"] == method
    assert {"SR", "SPL", "PSC", "H-Coll", "timeout", "ci95", "latency_ms"} <= set(metrics)
    for spec in eps:
        log = np.load(tmp_path / "episodes" / f"{spec['episode_id']}.npz")
        row = metrics_from_npz(tmp_path / "episodes" / f"{spec['episode_id']}.npz", max_steps=sim.episode.max_steps)
        assert row["success"] == bool(log["env_success"])          # the log tells what the env decided
        assert row["collision"] == bool(log["env_collision"])
        assert row["steps"] == len(log["actions"]) == len(log["robot"]) - 1
        assert log["humans"].shape[:2] == (len(log["robot"]), len(spec["humans"]))
    sr = np.mean([metrics_from_npz(p)["success"] for p in (tmp_path / "episodes").glob("*.npz")])
    assert metrics["SR"] == pytest.approx(sr)


def test_a_rerun_keeps_current_logs_and_replays_changed_ones(episodes, tmp_path):
    eps, _ = episodes
    sim = eval_sim_config(PARAMS["sim"], "home")
    evaluate(MethodSpec("astar"), sim, eps[:2], "final_position", tmp_path, workers=1, progress=False)
    first = tmp_path / "episodes" / f"{eps[0]['episode_id']}.npz"
    stamp = first.stat().st_mtime_ns
    evaluate(MethodSpec("astar"), sim, eps[:2], "final_position", tmp_path, workers=1, progress=False)
    assert first.stat().st_mtime_ns == stamp                          # kept
    evaluate(MethodSpec("astar"), sim, eps[:2], "position_subgoal", tmp_path, workers=1, progress=False)
    assert first.stat().st_mtime_ns != stamp                          # another run: replayed


def test_a_position_only_planner_knob_leaves_the_image_goal_runs_alone():
    import dataclasses

    from socialwm.eval.runner import run_hash
    from socialwm.planner.config import PlannerConfig

    sim = load_params("params.yaml", "test")["sim"]
    a, b = PlannerConfig(), PlannerConfig(position_distance="geodesic")
    spec = lambda p: MethodSpec("social_wm", {"planner_cfg": p})   # noqa: E731
    assert run_hash(spec(a), sim, "image_subgoal", 1.0) == run_hash(spec(b), sim, "image_subgoal", 1.0)
    assert run_hash(spec(a), sim, "final_position", 1.0) != run_hash(spec(b), sim, "final_position", 1.0)
    c = dataclasses.replace(a, candidates=5)                         # a knob of every goal setting
    assert run_hash(spec(a), sim, "image_subgoal", 1.0) != run_hash(spec(c), sim, "image_subgoal", 1.0)
