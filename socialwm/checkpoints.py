"""Self-describing model checkpoints, shared by the CVAE, the Diffusion Policy and the LeWM encoders.

A checkpoint is one torch file: the model's `describe()` header (architecture, shapes, normaliser
bounds), its weights on CPU, and an `extra` dict. Writes are atomic; reads turn a missing file into
FileNotFoundError and a corrupt or foreign one into `CheckpointError`, each one line naming the file.
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Callable

import torch

from socialwm import io
from socialwm.errors import ArtifactError

LOAD_ERRORS = (KeyError, RuntimeError, EOFError, TypeError, ValueError, AttributeError, OSError,
               pickle.UnpicklingError)


class CheckpointError(ArtifactError, ValueError):
    """A missing-in-substance or corrupt checkpoint (one line, names the file)."""


def save_checkpoint(model: torch.nn.Module, path, **extra) -> None:
    """`model.describe()` + CPU weights + extra, written atomically to path."""
    payload = {**model.describe(), "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
               "extra": extra}
    with io.atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path, build: Callable[[dict], torch.nn.Module], what: str, kind: str | None = None,
                    missing_hint: str = "", corrupt_hint: str = "", map_location="cpu") -> torch.nn.Module:
    """The model `build(payload)` with the file's weights loaded and `.extra` set, moved to map_location
    when that names a device (not yet in eval mode).

    kind: the header's "kind" the file must carry (None = not checked); what: the model's name in
    the messages; missing_hint / corrupt_hint: what the user should do."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {what} checkpoint missing; {missing_hint}")
    try:
        payload = torch.load(path, map_location=map_location, weights_only=False)
        if kind is not None and payload.get("kind") != kind:
            raise KeyError("kind")
        model = build(payload)
        model.load_state_dict(payload["state_dict"])
    except LOAD_ERRORS as err:
        raise CheckpointError(f"{path}: corrupt or incompatible {what} checkpoint ({type(err).__name__}: {err}); "
                              f"{corrupt_hint}") from None
    model.extra = payload.get("extra", {})
    if isinstance(map_location, (str, torch.device)):
        model = model.to(map_location)
    return model
