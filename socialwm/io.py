"""Atomic file writes, and checked reads of the artifacts one stage hands to the next.

Writes go to a temp name in the same folder, then rename: an interrupted stage never leaves a
half-written file under the name a later stage reads; at worst a `.*.tmp-*` file stays behind,
which the next run overwrites or ignores. Reads (`read_json`, `load_npz`, `load_npy`) turn a
missing, truncated, corrupt or stale-format file into one `ArtifactError` line naming the file,
what is wrong, and the `make` target that rebuilds it.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from socialwm.errors import ArtifactError, CorruptArtifactError, MissingArtifactError

_UMASK = os.umask(0)
os.umask(_UMASK)


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temp path beside `path`; on success rename it over `path`, on error delete it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=suffix or path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(tmp)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes 0600 files; give them the usual mode
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def remove_temps(folder: str | Path) -> int:
    """Delete the temp files (`.name.tmp-*`, `*.tmp.npy`) an interrupted run left under folder; their count."""
    temps = [p for p in Path(folder).rglob("*") if ".tmp" in p.name and p.is_file()
             and (p.name.startswith(".") and ".tmp-" in p.name or p.name.endswith(".tmp.npy"))]
    for p in temps:
        p.unlink(missing_ok=True)
    return len(temps)


def write_json(path: str | Path, obj: Any) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(obj, indent=2, sort_keys=False, default=_json_default) + "\n")


def write_text(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def savez(path: str | Path, compressed: bool = False, **arrays: np.ndarray) -> None:
    with atomic_path(path, suffix=".npz") as tmp:
        with open(tmp, "wb") as fh:
            (np.savez_compressed if compressed else np.savez)(fh, **arrays)


def stage_of(path: str | Path) -> tuple[str, str] | None:
    """(stage, profile) of a file under artifacts/<profile>/<stage>/ (a folder with a params stamp
    in artifacts/<profile>/.stamps); None elsewhere (e.g. the eval stages' shared caches)."""
    for folder in Path(path).parents:
        if (folder.parent / ".stamps").is_dir():
            stamped = (folder.parent / ".stamps" / f"{folder.name}.params.json").is_file()
            return (folder.name, folder.parent.name) if stamped else None
    return None


def artifact_error(path: str | Path, problem: str, stage: str | None = None,
                   missing: bool = False) -> ArtifactError:
    """'<path>: <problem>; rebuild it with `make <stage> PROFILE=<profile>`' as the error to raise.

    stage: the stage that writes the file (default: the artifact folder it lies in)."""
    path = Path(path)
    where = stage_of(path)
    stage = stage or (where[0] if where else None)
    if stage is None:
        hint = "a rerun rebuilds it" if not missing else "rerun the stage that writes it (see `make help`)"
    else:
        profile = where[1] if where else next((a for a, b in zip(path.parts, path.parts[1:]) if b == stage), None)
        hint = f"rebuild it with `make {stage}{f' PROFILE={profile}' if profile else ''}`"
    err = (MissingArtifactError if missing else CorruptArtifactError)(f"{path}: {problem}; {hint}")
    err.path, err.stage = path, stage
    return err


def read_json(path: str | Path, what: str = "file", stage: str | None = None, fields: tuple = ()) -> Any:
    """The JSON at path; ArtifactError when it is missing, corrupt, or lacks one of `fields`."""
    path = Path(path)
    if not path.is_file():
        raise artifact_error(path, f"missing {what}", stage, missing=True)
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise artifact_error(path, f"corrupt {what} ({getattr(err, 'msg', err)})", stage) from None
    lacking = [f for f in fields if not isinstance(data, dict) or f not in data]
    if lacking:
        raise artifact_error(path, f"{what} in another format (lacks {', '.join(map(repr, lacking))})", stage)
    return data


NPZ_ERRORS = (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile)


def load_npz(path: str | Path, what: str, stage: str | None = None, keys: tuple | None = None) -> dict[str, np.ndarray]:
    """The arrays `keys` (default: all) of the .npz at path, read into memory (no pickles);
    ArtifactError when it is missing, truncated, corrupt or lacks a key (another format)."""
    path = Path(path)
    if not path.is_file():
        raise artifact_error(path, f"missing {what}", stage, missing=True)
    try:
        with np.load(path, allow_pickle=False) as z:
            lacking = [k for k in keys or () if k not in z.files]
            arrays = {} if lacking else {k: z[k] for k in (keys or z.files)}
    except NPZ_ERRORS as err:
        raise artifact_error(path, f"truncated or corrupt {what} ({type(err).__name__}: {err})", stage) from None
    if lacking:
        raise artifact_error(path, f"{what} in another format (lacks {', '.join(map(repr, lacking))})", stage)
    return arrays


def load_npy(path: str | Path, what: str, stage: str | None = None, shape: tuple | None = None,
             dtype=None) -> np.ndarray:
    """The .npy at path memory-mapped read-only; ArtifactError when it is missing, truncated,
    corrupt, or not of `shape` / `dtype` (when given)."""
    path = Path(path)
    if not path.is_file():
        raise artifact_error(path, f"missing {what}", stage, missing=True)
    try:
        arr = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError, EOFError) as err:
        raise artifact_error(path, f"truncated or corrupt {what} ({err})", stage) from None
    if (shape is not None and arr.shape != tuple(shape)) or (dtype is not None and arr.dtype != dtype):
        want = f"{tuple(shape) if shape is not None else arr.shape} {np.dtype(dtype or arr.dtype)}"
        raise artifact_error(path, f"corrupt {what}: shape {arr.shape} {arr.dtype}, expected {want}", stage)
    return arr


def encode_jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> its JPEG file bytes as a flat uint8 array, at `quality` (0-100)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError(f"JPEG encoding failed for an image of shape {rgb.shape}")
    return buf.reshape(-1)


def decode_jpeg(buf: np.ndarray) -> np.ndarray | None:
    """JPEG file bytes (flat uint8) -> (H, W, 3) uint8 RGB, or None when they do not decode."""
    import cv2

    bgr = cv2.imdecode(buf, cv2.IMREAD_COLOR) if buf.size else None
    return None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def jpeg_round_trip(rgb: np.ndarray, quality: int) -> np.ndarray:
    """The image as it reads back from a JPEG at `quality`: what the collected dataset stores, and so what the
    planner and the goal localiser must see of any other view (goal images, live frames)."""
    return decode_jpeg(encode_jpeg(rgb, quality))


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def _json_default(obj: Any):
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")
