"""Writes are atomic: an interrupted write leaves the old file (or none), never a torn one."""
import os

import pytest

from socialwm import io


def test_a_failed_write_leaves_the_previous_file_and_no_temp(tmp_path):
    path = tmp_path / "stats.json"
    io.write_json(path, {"episodes": 1})
    with pytest.raises(RuntimeError):
        with io.atomic_path(path) as tmp:
            tmp.write_text('{"episo')           # interrupted half-way
            raise RuntimeError("killed")
    assert io.read_json(path) == {"episodes": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["stats.json"]


def test_written_files_get_the_usual_permissions(tmp_path):
    umask = os.umask(0)
    os.umask(umask)
    io.write_text(tmp_path / "a.md", "x")
    assert (tmp_path / "a.md").stat().st_mode & 0o777 == 0o666 & ~umask


def test_a_missing_or_corrupt_artifact_is_named(tmp_path):
    from socialwm.errors import ArtifactError

    with pytest.raises(ArtifactError, match="manifest.json: missing"):
        io.read_json(tmp_path / "manifest.json", "manifest")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ArtifactError, match="bad.json: corrupt"):
        io.read_json(tmp_path / "bad.json")
