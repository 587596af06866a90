"""The settings every trainer shares (world model, CVAE, Diffusion Policy, LeWM); imports no torch.

Each stage's training config inherits `TrainingConfig`, so its params.yaml section stays flat;
a stage overrides a field only to give it another default.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from socialwm.schema import check_bounds


@dataclass(frozen=True)
class TrainingConfig:
    """One run of `socialwm.training.Trainer`.

    An epoch is `windows_per_epoch` samples drawn from the train split (0 = every sample once) in
    batches of batch_size. AdamW at lr (weight_decay on weight matrices only), linear warmup over
    warmup_frac of the steps, then cosine decay to min_lr_frac x lr; grad_clip: the largest global
    gradient norm (0 = off). val_windows: held-out samples scored every epoch (0 = all). seed: every
    random draw of the run. num_threads: torch threads (0 = torch's default). device: 'auto' = CUDA
    when present. max_train_minutes: safety cap (0 = none); when reached, training stops after the
    running epoch, the model is saved and history.json says `truncated`. progress: a progress bar.
    """

    windows_per_epoch: int = field(default=0, metadata={"min": 0})
    batch_size: int = field(default=64, metadata={"min": 1, "max": 65536})
    lr: float = field(default=3e-4, metadata={"min": 1e-7, "max": 1.0})
    weight_decay: float = field(default=0.05, metadata={"min": 0.0, "max": 10.0})
    warmup_frac: float = field(default=0.05, metadata={"min": 0.0, "max": 0.9})
    min_lr_frac: float = field(default=0.05, metadata={"min": 0.0, "max": 1.0})
    grad_clip: float = field(default=1.0, metadata={"min": 0.0, "max": 1000.0})
    val_windows: int = field(default=2000, metadata={"min": 0})
    seed: int = field(default=0, metadata={"min": 0})
    num_threads: int = field(default=0, metadata={"min": 0, "max": 256})
    device: str = field(default="auto", metadata={"choices": ["auto", "cpu", "cuda"]})
    max_train_minutes: float = field(default=0.0, metadata={"min": 0.0})
    progress: bool = True

    def __post_init__(self):
        check_bounds(self)
