"""Stage 05: train the learned baselines (PPO point-nav, Falcon, NavThinker) on the simulator.

Reads:  params.yaml sections `sim`, `collect` (train_scenes: the training-scene pool), `rl`, `train_rl`; no
        artifact (the rows train on the simulator, so the stage runs on its own).
Writes: artifacts/<profile>/train_rl/<row>/{model.pt, history.json, summary.json, train.log} (checkpoint.pt while
        a row trains: a rerun resumes from it), artifacts/<profile>/train_rl/summary.json,
        reports/<profile>/train_rl.md (+ figures/train_rl_curves.png).
"""
import logging
import multiprocessing as mp
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from socialwm import io, pipeline  # noqa: E402


def train_one(task):
    """One row in its own process (spawned), torch at train_rl.num_threads."""
    name, rl_cfg, sim_cfg, run_cfg, scenes, out_dir = task
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = str(run_cfg.num_threads)
    from socialwm.rl.ppo import train_row

    log = logging.getLogger(f"socialwm.train_rl.{name}")
    log.setLevel(logging.INFO)
    log.handlers.clear()
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    fh = logging.FileHandler(Path(out_dir) / "train.log", mode="a")
    fh.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
    log.addHandler(fh)
    sh = logging.StreamHandler(sys.stderr)
    sh.setFormatter(logging.Formatter(f"[train_rl.{name}] %(message)s"))
    log.addHandler(sh)
    log.propagate = False
    return name, train_row(name, rl_cfg, sim_cfg, run_cfg, scenes, Path(out_dir), log)


def main():  # guarded: the row processes (spawn) import this file
    from socialwm.report.rl import load_histories, write_report

    with pipeline.stage("train_rl") as run:
        rl_cfg, cfg, sim_cfg = run.params["rl"], run.params["train_rl"], run.params["sim"]
        scenes = cfg.scenes or run.params["collect"].train_scenes
        tasks = [(name, rl_cfg, sim_cfg, cfg, scenes, str(run.out_dir / name)) for name in cfg.rows]
        workers = min(cfg.workers or len(tasks), len(tasks))
        run.log.info("training %s on %d home training scenes, %d steps each, %d at once", ", ".join(cfg.rows), scenes,
                     cfg.total_steps, workers)
        if workers == 1:
            results = dict(train_one(t) for t in tasks)
        else:
            with mp.get_context("spawn").Pool(workers) as pool:
                results = dict(pool.map(train_one, tasks, chunksize=1))
        summaries = {name: {k: v for k, v in s.items() if k != "key"} for name, s in results.items()}
        for name, s in summaries.items():
            run.log.info("%s: %d steps in %.0f s%s, SR %s, H-Coll %s (training episodes)", name, s["env_steps"],
                         s["train_s"], " (time-capped)" if s["truncated"] else "", s["final_SR"], s["final_H-Coll"])
        settings = {"observation": f"{rl_cfg.frame_stack} x {rl_cfg.depth_rays}-ray depth scans "
                                   f"(0-{rl_cfg.depth_max_m:g} m), point goal (distance, cos, sin), previous action",
                    "network": f"1-D conv depth encoder, {rl_cfg.layers} x {rl_cfg.hidden} core",
                    "PPO": f"{cfg.envs} envs x {rl_cfg.rollout_steps} steps, {rl_cfg.epochs} epochs x "
                           f"{rl_cfg.minibatches} minibatches, lr {rl_cfg.lr}, clip {rl_cfg.clip}, entropy "
                           f"{rl_cfg.entropy_coef}, gamma {rl_cfg.gamma}, lambda {rl_cfg.gae_lambda}",
                    "scenes": f"home family, train split, scenes 0-{scenes - 1}",
                    "steps per row": f"{cfg.total_steps:,} (cap {cfg.max_train_minutes:g} min)" if cfg.max_train_minutes
                    else f"{cfg.total_steps:,}",
                    "rows at once / torch threads": f"{workers} / {cfg.num_threads}",
                    "machine": pipeline.machine_description()}
        write_report(run.report_dir, run.profile, summaries, load_histories(run.artifacts_root, cfg.rows), settings)
        io.write_json(run.out_dir / "summary.json", {"rows": summaries, "scenes": scenes})
        run.summary(**{f"{n}_steps": s["env_steps"] for n, s in summaries.items()},
                    train_s=max(s["train_s"] for s in summaries.values()))


if __name__ == "__main__":
    main()
