"""Stage 06: closed-loop evaluation with image goals (paper Table "goal settings").

Reads:  params.yaml sections `sim`, `encoder`, `planner`, `eval`; the world-model and CVAE checkpoints
        (stages 03, 04) and tau (calibrated as in stage 05, shared through eval/planner_calibration.json).
Writes: artifacts/<profile>/eval/{image_subgoal,final_image}/social_wm/{metrics.json, episodes.csv, episodes/},
        artifacts/<profile>/eval_image_subgoal/summary.json, reports/<profile>/eval_<goal>.md (+ figures).
Goal images are rendered at the goal / at each topological-memory node, facing along the route,
without pedestrians. `--goal G` evaluates one goal setting only (`make eval GOAL=G`).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402
from socialwm.eval import experiment  # noqa: E402

GOALS = ("image_subgoal", "final_image")


def main():  # guarded: the evaluation's worker processes (spawn) import this file
    with pipeline.stage("eval_image_subgoal", add_args=lambda p: p.add_argument("--goal", choices=GOALS)) as run:
        tau = experiment.planner_tau(run, run.log)
        methods = experiment.method_specs(run, ["social_wm"], tau["tau"])
        goals = [run.extra_args.goal] if run.extra_args.goal else list(GOALS)
        results = {goal: experiment.run_goal(run, goal, "home", methods) for goal in goals}
        path = run.out_dir / "summary.json"
        previous = io.read_json(path, "stage summary").get("results", {}) if path.exists() else {}
        io.write_json(path, {"tau": tau["tau"], "results": {**previous, **experiment.summary(results)}})
        run.summary(**{f"{goal}_sr": r["social_wm"]["SR"] for goal, r in results.items()})


if __name__ == "__main__":
    main()
