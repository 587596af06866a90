"""Writes are atomic: an interrupted write leaves the old file (or none), never a torn one; reads of a
missing, truncated or stale-format artifact name the file and its make target; one holder per profile."""
import os

import numpy as np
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


def _stage_tree(tmp_path):
    """artifacts/test/{.stamps/collect.params.json, collect/} as `make` lays it out."""
    root = tmp_path / "artifacts" / "test"
    (root / ".stamps").mkdir(parents=True)
    (root / ".stamps" / "collect.params.json").write_text("{}\n")
    (root / "collect" / "shards").mkdir(parents=True)
    return root


def test_a_truncated_or_stale_npz_names_the_file_and_the_make_target(tmp_path):
    from socialwm.errors import CorruptArtifactError, MissingArtifactError

    root = _stage_tree(tmp_path)
    path = root / "collect" / "shards" / "shard_00000.npz"
    io.savez(path, robot=np.zeros((3, 3)))
    assert io.load_npz(path, "collect shard", keys=("robot",))["robot"].shape == (3, 3)
    with pytest.raises(CorruptArtifactError,
                       match=r"shard_00000.npz: collect shard in another format \(lacks 'nominal'\); "
                             r"rebuild it with `make collect PROFILE=test`"):
        io.load_npz(path, "collect shard", keys=("robot", "nominal"))
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(CorruptArtifactError, match=r"shard_00000.npz: truncated or corrupt collect shard \(BadZipFile"):
        io.load_npz(path, "collect shard")
    with pytest.raises(MissingArtifactError,
                       match="shard_00001.npz: missing collect shard; rebuild it with `make collect"):
        io.load_npz(path.with_name("shard_00001.npz"), "collect shard")
    err = pytest.raises(CorruptArtifactError, io.load_npz, path, "collect shard").value
    assert (err.path, err.stage) == (path, "collect")


def test_a_wrong_shape_npy_is_named(tmp_path):
    path = tmp_path / "tokens.npy"
    np.save(path, np.zeros((4, 2), np.float16))
    assert io.load_npy(path, "token shard", "encode_cache", shape=(4, 2), dtype=np.float16).shape == (4, 2)
    with pytest.raises(ValueError, match=r"tokens.npy: corrupt token shard: shape \(4, 2\) float16, expected \(5, 2\)"):
        io.load_npy(path, "token shard", "encode_cache", shape=(5, 2), dtype=np.float16)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match=r"tokens.npy: truncated or corrupt token shard.*make encode_cache"):
        io.load_npy(path, "token shard", "encode_cache")


def test_temps_of_a_killed_run_are_removed_and_nothing_else(tmp_path):
    keep = tmp_path / "a" / "metrics.json"
    io.write_json(keep, {})
    (tmp_path / "a" / ".metrics.json.tmp-x1y2.json").write_text("{")
    (tmp_path / "a" / "shard_00000.tmp.npy").write_bytes(b"")
    assert io.remove_temps(tmp_path) == 2
    assert [p.name for p in (tmp_path / "a").iterdir()] == ["metrics.json"]


def test_a_second_holder_is_refused_with_the_first_ones_pid_and_a_dead_ones_lock_is_taken_over(tmp_path):
    import subprocess
    import sys

    from socialwm import lock
    from socialwm.errors import LockedError

    hold = ("import sys, time; from socialwm import lock; fh = lock.acquire(sys.argv[1], 'train_wm'); "
            "print('held', flush=True); time.sleep(60)")
    holder = subprocess.Popen([sys.executable, "-c", hold, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(LockedError, match=rf"in use by pid {holder.pid} \(stage train_wm, started "):
            lock.acquire(tmp_path, "collect")
    finally:
        holder.kill()
        holder.wait()
    fh = lock.acquire(tmp_path, "collect")           # the kernel dropped the dead holder's lock
    assert f'"pid": {os.getpid()}' in (tmp_path / ".lock").read_text()
    lock.release(fh)


def test_jpeg_helpers_round_trip_an_image_and_refuse_garbage():
    """The one JPEG codec of the package: RGB in, RGB out (channel order kept: a red image stays red), the bytes
    decode to what jpeg_round_trip returns, and bytes that are no JPEG give None rather than an image."""
    img = np.zeros((24, 32, 3), np.uint8)
    img[..., 0] = 200                                    # red
    img[8:16, 8:24] = (20, 40, 220)                      # a blue block
    buf = io.encode_jpeg(img, 95)
    assert buf.dtype == np.uint8 and buf.ndim == 1 and buf[:2].tolist() == [0xFF, 0xD8]   # the JPEG marker
    back = io.decode_jpeg(buf)
    assert back.shape == img.shape and np.abs(back.astype(int) - img).mean() <= 6    # chroma subsampling blurs edges
    assert back[2, 2, 0] > 180 and back[2, 2, 2] < 30 and back[12, 16, 2] > 180
    np.testing.assert_array_equal(io.jpeg_round_trip(img, 95), back)
    assert np.abs(io.jpeg_round_trip(img, 20).astype(int) - img).sum() > np.abs(back.astype(int) - img).sum()
    assert io.decode_jpeg(np.frombuffer(b"not a jpeg", np.uint8)) is None
    assert io.decode_jpeg(np.zeros(0, np.uint8)) is None
