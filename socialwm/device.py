"""The one device rule of every stage: the `device` setting ('auto', 'cpu' or 'cuda') -> torch.device."""
from __future__ import annotations

import os

import torch
import torch.distributed as dist


def resolve_device(name: str) -> torch.device:
    """'auto' = CUDA when present, else the CPU; 'cuda' without CUDA is an error. Under torch.distributed
    CUDA is this process's GPU (LOCAL_RANK)."""
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device: 'cuda' requested but CUDA is not available; use 'auto' or 'cpu'")
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name == "cuda" and dist.is_available() and dist.is_initialized():
        return torch.device("cuda", int(os.environ.get("LOCAL_RANK", 0)))
    return torch.device(name)
