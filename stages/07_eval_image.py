"""Stage 07: closed-loop evaluation with image goals, final image and image subgoal (paper Table "goal settings").

Reads:  params.yaml sections `sim`, `encoder`, `world_model`, `planner`, `eval` (and `collect.jpeg_quality`);
        the world-model and CVAE checkpoints (stages 03, 04) and tau (calibrated as in stage 06, shared
        through eval/planner_calibration.json).
Writes: artifacts/<profile>/eval/{final_image,image_subgoal}/{social_wm,social_wm_plus}/{metrics.json, episodes.csv,
        episodes/} (Social-WM+ when eval.methods names it: its goal localiser from stage 04 places the goal images
        on the map),
        artifacts/<profile>/eval_image/{summary.json, diagnostics.json}, reports/<profile>/eval_<goal>.md (+ figures).
Goal images are rendered at the goal / at each topological-memory node, facing along the route,
without pedestrians. `--goal G` evaluates one goal setting only (`make eval GOAL=G`).
Then the image-goal diagnostics (socialwm/eval/diagnostics.py, params `eval.diag_*`; docs/metrics.md):
closest approach and SR at wider radii, route progress, the goal-cost landscape and the candidate
rankings at logged states, into diagnostics.json and a section of each eval_<goal>.md.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import pipeline  # noqa: E402
from socialwm.eval import diagnostics, experiment  # noqa: E402
from socialwm.eval.goals import stage_goals  # noqa: E402
from socialwm.report.image_diag import write_sections  # noqa: E402

GOALS = stage_goals("eval_image")


def main():  # guarded: the evaluation's worker processes (spawn) import this file
    with pipeline.stage("eval_image", add_args=lambda p: p.add_argument("--goal", choices=GOALS)) as run:
        setup = experiment.EvalSetup.from_params(run.params, run.artifacts_root, run.report_dir, run.log)
        tau = experiment.planner_tau(setup)
        rows = [m for m in experiment.IMAGE_METHODS if m == "social_wm" or m in setup.eval.methods]
        methods = experiment.method_specs(setup, rows, tau["tau"])
        goals = [run.extra_args.goal] if run.extra_args.goal else list(GOALS)
        results = {goal: experiment.run_goal(setup, goal, "home", methods, tau) for goal in goals}
        experiment.write_summary(run.out_dir / "summary.json", tau["tau"], results)
        diag = diagnostics.write(run.out_dir / "diagnostics.json", diagnostics.run(setup, goals, tau["tau"], run.log))
        write_sections(diag, run.report_dir, goals)
        run.summary(**{f"{goal}_sr": r["social_wm"]["SR"] for goal, r in results.items()})


if __name__ == "__main__":
    main()
