"""The pipeline's params schema in one table: which dataclass validates each params.yaml section,
and which sections each stage's staleness stamp covers.

Kept apart from `socialwm.config` and `socialwm.pipeline` (which every stage's Makefile rule
depends on) so that registering a new section or stage does not make every earlier stage stale.
"""
from __future__ import annotations

# The stage list, in order (stage N is stages/<NN>_<name>.py, its artifacts artifacts/<profile>/<name>/,
# its make target `make <name>`), with the params sections whose change makes it stale: its stamp,
# and all that `pipeline.StageRun.params` lets it read. Code and input artifacts are tracked by the
# Makefile; this is only the params half of the staleness rule.
STAGE_SECTIONS: dict[str, tuple[str, ...]] = {
    "collect": ("sim", "collect"),
    "encode_cache": ("encoder", "encode_cache"),
    "train_wm": ("sim", "world_model", "train_wm"),                       # sim: the robot's action bounds
    "train_cvae": ("sim", "collect", "world_model", "cvae", "train_cvae", "localiser", "train_localiser"),
    "train_rl": ("sim", "collect", "rl", "train_rl"),                     # collect: the training-scene pool
    "eval_position": ("sim", "collect", "encoder", "world_model", "planner", "eval"),  # collect: JPEG quality
    "eval_image": ("sim", "collect", "encoder", "world_model", "planner", "eval", "localiser"),
    "ablations": ("sim", "collect", "encoder", "world_model", "planner", "eval", "ablations", "diffusion",
                  "train_diffusion", "latent_ablation"),
    "report": ("sim", "planner", "eval", "report"),
}


def stage_script(name: str) -> str:
    """'eval_image' -> 'stages/07_eval_image.py'."""
    return f"stages/{list(STAGE_SECTIONS).index(name) + 1:02d}_{name}.py"


def section_types() -> dict[str, type]:
    """Section name -> dataclass; each lives in a package's config.py, none of which imports torch."""
    from socialwm.cvae.config import CVAEConfig, TrainCVAEConfig
    from socialwm.diffusion.config import DiffusionConfig, TrainDiffusionConfig
    from socialwm.encoders.config import EncodeCacheConfig, EncoderConfig
    from socialwm.eval.config import AblationsConfig, EvalConfig
    from socialwm.latent.config import LatentAblationConfig
    from socialwm.localiser.config import LocaliserConfig, TrainLocaliserConfig
    from socialwm.planner.config import PlannerConfig
    from socialwm.report.config import ReportConfig
    from socialwm.rl.config import RLConfig, TrainRLConfig
    from socialwm.sim.config import CollectConfig, SimConfig
    from socialwm.wm.config import TrainWMConfig, WorldModelConfig

    return {
        "sim": SimConfig,
        "collect": CollectConfig,
        "encoder": EncoderConfig,
        "encode_cache": EncodeCacheConfig,
        "world_model": WorldModelConfig,
        "train_wm": TrainWMConfig,
        "cvae": CVAEConfig,
        "train_cvae": TrainCVAEConfig,
        "localiser": LocaliserConfig,
        "train_localiser": TrainLocaliserConfig,
        "rl": RLConfig,
        "train_rl": TrainRLConfig,
        "planner": PlannerConfig,
        "eval": EvalConfig,
        "ablations": AblationsConfig,
        "diffusion": DiffusionConfig,
        "train_diffusion": TrainDiffusionConfig,
        "latent_ablation": LatentAblationConfig,
        "report": ReportConfig,
    }
