"""Stage 08: the paper's ablations (Tables "goal settings", "planners", "realizable-action learning",
"latent representation"; paper sections 4.4-4.8).

Reads:  params.yaml sections `ablations`, `diffusion`, `train_diffusion`, `latent_ablation` and the
        evaluation's (`sim`, `collect`, `encoder`, `world_model`, `planner`, `eval`); the checkpoints of
        stages 03 / 04, the collect data and encode cache (01 / 02), the results of stages 06 / 07.
Writes: artifacts/<profile>/ablations/{<name>.json, <name>.meta.json, <name>/<row>/...,
        diffusion/, latent/, summary.json}, reports/<profile>/ablations.md.
`--only NAME` runs one ablation (its json files are replaced, the others' kept); a full run removes the
json files of ablations no longer in `ablations.run`, so that the report shows them as not run.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import ablations, io, pipeline  # noqa: E402


def main():  # guarded: the evaluation's worker processes (spawn) import this file
    with pipeline.stage("ablations", add_args=lambda p: p.add_argument("--only", choices=ablations.ABLATIONS)) as run:
        from socialwm.eval import experiment
        from socialwm.report.ablations import write_ablations_report

        cfg, params = run.params["ablations"], run.params
        setup = experiment.EvalSetup.from_params(params, run.artifacts_root, run.report_dir, run.log)
        tau = experiment.planner_tau(setup)
        names = [run.extra_args.only] if run.extra_args.only else list(cfg.run)
        for name in names:
            run.log.info("ablation %s", name)
            ablations.run_ablation(name, cfg, setup, tau, run.out_dir,
                                   (params["diffusion"], params["train_diffusion"]), params["latent_ablation"])
        if not run.extra_args.only:  # a full run reports exactly `ablations.run`: results of dropped names go
            for name in sorted(set(ablations.ABLATIONS) - set(names)):
                for suffix in (".json", ".meta.json"):
                    if (run.out_dir / f"{name}{suffix}").is_file():
                        run.log.info("removing %s%s: not in ablations.run", name, suffix)
                        (run.out_dir / f"{name}{suffix}").unlink()
        done = [name for name in ablations.ABLATIONS if (run.out_dir / f"{name}.json").is_file()]
        meta = [io.read_json(run.out_dir / f"{name}.meta.json", f"ablation {name}") for name in done
                if (run.out_dir / f"{name}.meta.json").is_file()]
        n = next((m["episodes"] for m in meta if m.get("episodes")), 0)
        write_ablations_report(run.report_dir, run.artifacts_root, experiment.differences(setup, n, tau))
        io.write_json(run.out_dir / "summary.json", {name: sorted(io.read_json(run.out_dir / f"{name}.json", name))
                                                     for name in done})
        run.summary(ablations=done)


if __name__ == "__main__":
    main()
