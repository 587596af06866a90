"""Self-describing model checkpoints, shared by the world model, the CVAE, the Diffusion Policy and the LeWM encoders.

A checkpoint is one torch file: the model's `describe()` header (architecture, shapes, normaliser
bounds), its weights on CPU, and an `extra` dict. Writes are atomic; reads turn a missing file into
`MissingArtifactError` (a FileNotFoundError) and a corrupt or foreign one into `CheckpointError`, each
one line naming the file.
"""
from __future__ import annotations

import pickle
from pathlib import Path
from typing import Callable

import torch

from socialwm import io
from socialwm.errors import CorruptArtifactError, MissingArtifactError

LOAD_ERRORS = (KeyError, RuntimeError, EOFError, TypeError, ValueError, AttributeError, OSError,
               pickle.UnpicklingError)


class CheckpointError(CorruptArtifactError):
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
    where = io.stage_of(path)
    if not path.is_file():
        err = MissingArtifactError(f"{path}: {what} checkpoint missing; {missing_hint}")
        err.path, err.stage = path, where and where[0]
        raise err
    try:
        payload = torch.load(path, map_location=map_location, weights_only=False)
        if kind is not None and payload.get("kind") != kind:
            raise KeyError("kind")
        model = build(payload)
        model.load_state_dict(payload["state_dict"])
    except LOAD_ERRORS as err:
        error = CheckpointError(f"{path}: corrupt or incompatible {what} checkpoint ({type(err).__name__}: {err}); "
                                f"{corrupt_hint}")
        error.path, error.stage = path, where and where[0]
        raise error from None
    model.extra = payload.get("extra", {})
    if isinstance(map_location, (str, torch.device)):
        model = model.to(map_location)
    return model


# ---- resumable training state (<out>/checkpoint.pt of the trainers) ------------------------------
def save_training_state(path, fingerprint: dict, model: torch.nn.Module, optimizer, epoch: int, step: int,
                        history: list) -> None:
    """What a resumed run needs (weights, optimiser, counters, history), keyed by the run's fingerprint."""
    state = {"fingerprint": fingerprint, "epoch": epoch, "step": step, "history": history,
             "model": model.state_dict(), "optimizer": optimizer.state_dict()}
    with io.atomic_path(path) as tmp:
        torch.save(state, tmp)


def load_training_state(path, fingerprint: dict, model: torch.nn.Module, optimizer, device, name: str,
                        log) -> tuple[int, int, list] | None:
    """(epoch, step, history) after loading model and optimiser from `save_training_state`'s file when it
    was made with the same fingerprint; None (start over, said in the log as `name`) when the file is
    missing, unreadable or made with other settings."""
    path = Path(path)
    if not path.is_file():
        return None
    try:
        state = torch.load(path, map_location=device, weights_only=False)
        if state.get("fingerprint") != fingerprint:
            log.info("%s: checkpoint %s was made with other settings; starting over", name, path)
            return None
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        return state["epoch"], state["step"], state["history"]
    except (RuntimeError, EOFError, OSError, KeyError, pickle.UnpicklingError) as err:
        log.warning("%s: unreadable checkpoint %s (%s); starting over", name, path, err)
        return None
