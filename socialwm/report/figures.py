"""Small shared helpers for report figures: a headless matplotlib and atomic PNG writes."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from socialwm import io


def plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    return pyplot


def save_figure(fig, path: str | Path, dpi: int = 110) -> str:
    """Save a matplotlib figure atomically; returns the file name (for markdown links)."""
    with io.atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    plt().close(fig)
    return Path(path).name


def save_image(rgb: np.ndarray, path: str | Path) -> str:
    """Save an RGB uint8 image as PNG atomically."""
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(rgb[:, :, ::-1]))
    if not ok:
        raise ValueError(f"could not encode {path}")
    io.write_bytes(path, buf.tobytes())
    return Path(path).name


def md_table(header: list[str], rows: list[list]) -> str:
    def fmt(v):
        if isinstance(v, float):
            return f"{v:.1f}" if abs(v) >= 10 else f"{v:.3f}"
        return str(v)

    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(fmt(v) for v in row) + " |" for row in rows]
    return "\n".join(lines)
