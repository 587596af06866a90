"""Stage 06: closed-loop evaluation with position goals (paper Table "main results", "goal settings").

Reads:  params.yaml sections `sim`, `encoder`, `world_model`, `planner`, `eval` (and `collect.jpeg_quality`);
        artifacts/<profile>/train_wm/social_wm/model.pt, artifacts/<profile>/train_cvae/model.pt,
        the val split of collect + encode_cache (to calibrate tau).
Writes: artifacts/<profile>/eval/{final_position,position_subgoal}/<method>/{metrics.json, episodes.csv, episodes/},
        artifacts/<profile>/eval_transfer/final_position/<method>/... (zero-shot transfer family),
        artifacts/<profile>/eval_clearance_off/final_position/<method>/... (pedestrians that do not stop short),
        artifacts/<profile>/eval_position/summary.json, reports/<profile>/eval_<goal>.md (+ figures).
`--goal G` evaluates one goal setting only (what `make eval GOAL=G` runs).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import pipeline  # noqa: E402
from socialwm.eval import experiment  # noqa: E402
from socialwm.eval.goals import stage_goals  # noqa: E402

GOALS = stage_goals("eval_position")


def main():  # guarded: the evaluation's worker processes (spawn) import this file
    with pipeline.stage("eval_position", add_args=lambda p: p.add_argument("--goal", choices=GOALS)) as run:
        setup = experiment.EvalSetup.from_params(run.params, run.artifacts_root, run.report_dir, run.log)
        tau = experiment.planner_tau(setup)
        run.log.info("tau = %.4f (%s; chunk AUROC %s)", tau["tau"], tau["rule"], tau.get("auroc_chunks"))
        methods = experiment.method_specs(setup, setup.eval.methods, tau["tau"])
        goals = [run.extra_args.goal] if run.extra_args.goal else list(GOALS)
        results = {goal: experiment.run_goal(setup, goal, "home", methods, tau) for goal in goals}
        if setup.eval.transfer_episodes and not run.extra_args.goal:
            results["transfer/final_position"] = experiment.run_goal(setup, "final_position", "transfer", methods, tau)
        if setup.eval.clearance_off and run.extra_args.goal in (None, "final_position"):
            results["clearance_off/final_position"] = experiment.run_goal(setup, "final_position", "home", methods, tau,
                                                                          pedestrians="clearance_off")
        experiment.write_summary(run.out_dir / "summary.json", tau["tau"], results)
        social = results.get("final_position", {}).get("social_wm")
        astar = results.get("final_position", {}).get("astar")
        if social and astar:
            run.summary(social_wm_sr=social["SR"], social_wm_hcoll=social["H-Coll"], astar_sr=astar["SR"],
                        astar_hcoll=astar["H-Coll"], latency_ms=social["latency_ms"]["median"])


if __name__ == "__main__":
    main()
