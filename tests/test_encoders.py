"""Frozen encoders: the pretrained weights are real, outputs have the contract's shapes, and the
DINOv2 backbone loads the official checkpoint layout strictly."""
import hashlib
from dataclasses import replace

import cv2
import matplotlib.cbook as cbook
import numpy as np
import pytest
import torch
import torch.nn.functional as F

from socialwm.encoders.config import EncodeCacheConfig, EncoderConfig
from socialwm.encoders.dinov2 import DinoV2ViTS14Encoder, MissingCheckpointError
from socialwm.encoders.efficientnet_lite import EfficientNetLite0Encoder
from socialwm.encoders.registry import make_encoder

MILITARY_UNIFORM = 652  # ImageNet-1k class of the Grace Hopper portrait


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """One intra-op thread: on a shared 2-core box OpenMP barriers with 2 threads can be 10-30x slower."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def sample_rgb(name):
    bgr = cv2.imread(cbook.get_sample_data(name, asfileobj=False), cv2.IMREAD_COLOR)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


@pytest.fixture(scope="module")
def effnet():
    return make_encoder(EncoderConfig(name="efficientnet_lite0", tokens=16, image_size=224, device="cpu"))


@pytest.fixture(scope="module")
def photos():
    hopper = sample_rgb("grace_hopper.jpg")
    present = sample_rgb("Minduka_Present_Blue_Pack.png")
    dem = np.load(cbook.get_sample_data("jacksboro_fault_dem.npz", asfileobj=False))["elevation"]
    dem = np.repeat((255 * (dem - dem.min()) / np.ptp(dem)).astype(np.uint8)[..., None], 3, axis=-1)
    return {"hopper": hopper, "hopper_mirror": np.ascontiguousarray(hopper[:, ::-1]),
            "present": present, "terrain": dem}


def mirror_margin(encoder, photos):
    """cos(photo, its mirror) - mean cos(photo, unrelated picture), on global embeddings."""
    with torch.inference_mode():
        g = {k: encoder.global_embedding(encoder.preprocess(v))[0] for k, v in photos.items()}
    cos = lambda a, b: F.cosine_similarity(g[a], g[b], dim=0).item()
    unrelated = np.mean([cos("hopper", "present"), cos("hopper", "terrain")])
    return cos("hopper", "hopper_mirror") - unrelated


def test_efficientnet_weights_are_imagenet_pretrained(effnet, photos):
    """A photo and its mirror look alike to a pretrained net and unrelated pictures do not;
    a randomly initialised copy of the same network sees almost no difference."""
    torch.manual_seed(0)
    random_net = EfficientNetLite0Encoder(tokens=16, image_size=224, pretrained=False)
    pretrained, random_init = mirror_margin(effnet, photos), mirror_margin(random_net, photos)
    assert pretrained > 0.6, pretrained
    assert random_init < 0.1, random_init
    with torch.inference_mode():
        top5 = effnet.classify(effnet.preprocess(photos["hopper"])).topk(5).indices[0].tolist()
    assert MILITARY_UNIFORM in top5


def test_efficientnet_records_the_weights_file(effnet):
    with open(effnet.weights_path, "rb") as fh:
        assert effnet.weights_sha256 == hashlib.sha256(fh.read()).hexdigest()
    assert effnet.describe()["weights"]["file"] == "efficientnet-lite0-57934424.pth"


@pytest.mark.parametrize("tokens", [16, 4])
def test_token_shapes(effnet, tokens):
    enc = EfficientNetLite0Encoder(tokens=tokens, image_size=128)
    frames = np.random.default_rng(0).integers(0, 256, (3, 128, 128, 3), dtype=np.uint8)
    with torch.inference_mode():
        x = enc.preprocess(frames)
        tok, glob = enc.features(x)
        assert enc(x).shape == (3, tokens, 320) == tok.shape
        assert enc.global_embedding(x).shape == (3, 320) == glob.shape
    assert enc.dim == 320 and enc.tokens == tokens and enc.image_size == 128
    # global = mean of the map, pooled tokens tile the same map: with M=16 on a 4x4 grid they agree
    if tokens == 16:
        torch.testing.assert_close(tok.mean(dim=1), glob, rtol=1e-4, atol=1e-5)


def test_preprocess_handles_any_uint8_frames(effnet):
    rng = np.random.default_rng(1)
    single = rng.integers(0, 256, (37, 50, 3), dtype=np.uint8)
    batch = rng.integers(0, 256, (2, 300, 180, 3), dtype=np.uint8)
    assert effnet.preprocess(single).shape == (1, 3, 224, 224)
    assert effnet.preprocess(batch).shape == (2, 3, 224, 224)
    assert effnet.preprocess(torch.from_numpy(batch)).shape == (2, 3, 224, 224)
    assert effnet.preprocess([single, batch[0]]).shape == (2, 3, 224, 224)
    mean_colour = np.broadcast_to(np.array([124, 116, 104], np.uint8), (1, 10, 10, 3))
    assert effnet.preprocess(mean_colour).abs().max() < 0.02  # ImageNet normalisation
    with pytest.raises(ValueError):
        effnet.preprocess(batch.astype(np.float32))


def test_encoders_are_frozen(effnet):
    effnet.train()
    assert not effnet.training and not any(m.training for m in effnet.modules())
    assert not any(p.requires_grad for p in effnet.parameters())
    x = effnet.preprocess(np.zeros((1, 64, 64, 3), np.uint8))
    assert not effnet(x).requires_grad


def official_dinov2_vits14_state_dict(seed=0):
    """Random tensors under the official dinov2_vits14_pretrain.pth key names and shapes."""
    g = torch.Generator().manual_seed(seed)
    d, hidden = 384, 1536
    shapes = {"cls_token": (1, 1, d), "pos_embed": (1, 1370, d), "mask_token": (1, d),
              "patch_embed.proj.weight": (d, 3, 14, 14), "patch_embed.proj.bias": (d,)}
    for i in range(12):
        b = f"blocks.{i}."
        shapes.update({b + "norm1.weight": (d,), b + "norm1.bias": (d,),
                       b + "attn.qkv.weight": (3 * d, d), b + "attn.qkv.bias": (3 * d,),
                       b + "attn.proj.weight": (d, d), b + "attn.proj.bias": (d,),
                       b + "ls1.gamma": (d,), b + "norm2.weight": (d,), b + "norm2.bias": (d,),
                       b + "mlp.fc1.weight": (hidden, d), b + "mlp.fc1.bias": (hidden,),
                       b + "mlp.fc2.weight": (d, hidden), b + "mlp.fc2.bias": (d,), b + "ls2.gamma": (d,)})
    shapes.update({"norm.weight": (d,), "norm.bias": (d,)})
    return {k: 0.02 * torch.randn(s, generator=g) for k, s in shapes.items()}


def test_dinov2_loads_official_layout_strictly(tmp_path):
    state = official_dinov2_vits14_state_dict()
    path = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(state, path)
    enc = make_encoder(EncoderConfig(name="dinov2_vits14", image_size=224, dinov2_checkpoint=str(path), device="cpu"))
    assert enc.weights_sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    torch.testing.assert_close(enc.vit.blocks[11].mlp.fc2.weight, state["blocks.11.mlp.fc2.weight"])
    frames = np.random.default_rng(0).integers(0, 256, (2, 96, 96, 3), dtype=np.uint8)
    with torch.inference_mode():
        tok, cls = enc.features(enc.preprocess(frames))  # 224: 16x16 patches, pos-embed interpolated
    assert tok.shape == (2, 16, 384) and cls.shape == (2, 384) and enc.dim == 384
    small = DinoV2ViTS14Encoder(tokens=4, image_size=56, checkpoint=str(path))  # 4x4 patches
    with torch.inference_mode():
        x = small.preprocess(frames)
        assert x.shape == (2, 3, 56, 56)
        assert small(x).shape == (2, 4, 384) and small.global_embedding(x).shape == (2, 384)
    del state["mask_token"]
    torch.save(state, path)
    with pytest.raises(RuntimeError, match="mask_token"):
        DinoV2ViTS14Encoder(checkpoint=str(path))


def test_dinov2_missing_checkpoint_says_where_to_put_it(tmp_path):
    where = tmp_path / "checkpoints" / "dinov2_vits14_pretrain.pth"
    with pytest.raises(MissingCheckpointError) as err:
        make_encoder(EncoderConfig(name="dinov2_vits14", image_size=224, dinov2_checkpoint=str(where)))
    assert str(where) in str(err.value) and "official DINOv2 release" in str(err.value)


def test_configs_reject_bad_values():
    with pytest.raises(ValueError, match="tokens"):
        EncoderConfig(tokens=10)
    with pytest.raises(ValueError, match="image_size"):
        EncoderConfig(name="dinov2_vits14", image_size=100)
    with pytest.raises(ValueError, match="name"):
        EncoderConfig(name="resnet50")
    with pytest.raises(ValueError, match="batch_size"):
        EncodeCacheConfig(batch_size=0)


def rendered_frames(size, n=8):
    """n ego views of the renderer's demo scene at size x size, the robot walking and turning."""
    from socialwm.sim.config import CameraConfig
    from socialwm.sim.demo import demo_scene
    from socialwm.sim.render import EgoRenderer

    ren = EgoRenderer(CameraConfig(width=size, height=size))
    walls, tex, rgb, humans, hrgb = demo_scene(6)
    return np.stack([ren.render(walls, tex, rgb, np.array([1.5 + 0.9 * i, 4.0 + 0.3 * np.sin(i), 0.8 * i]), humans,
                                hrgb, style="home" if i % 2 else "transfer")[0] for i in range(n)])


@pytest.mark.parametrize("image_size, frame_size", [(128, 128), (64, 48)])
def test_openvino_runtime_equals_torch_eager(image_size, frame_size):
    """Same weights through OpenVINO: tokens and global features of real rendered frames, at batch 8 and
    batch 1, within 1e-4 of the largest torch feature (fp32 kernels that differ in summation order
    stay ~1e-6 relative; a bf16 or fp16 path would be ~1e-2)."""
    cfg = EncoderConfig(name="efficientnet_lite0", tokens=16, image_size=image_size, device="cpu")
    eager, compiled = make_encoder(cfg), make_encoder(replace(cfg, runtime="openvino"))
    assert (eager.runtime, compiled.runtime) == ("torch", "openvino")
    assert compiled.describe()["runtime"] == "openvino" and compiled.weights_sha256 == eager.weights_sha256
    frames = rendered_frames(frame_size)
    with torch.inference_mode():
        x = eager.preprocess(frames)
        want, got = eager.features(x), compiled.features(x)
        one = compiled.features(x[:1])
    for w, g, g1 in zip(want, got, one):
        assert g.shape == w.shape and g.dtype == torch.float32
        tol = 1e-4 * float(w.abs().max())
        assert float((g - w).abs().max()) <= tol and float((g1 - w[:1]).abs().max()) <= tol
    with torch.inference_mode():  # forward / global_embedding take the same path
        torch.testing.assert_close(compiled(x), got[0], rtol=0, atol=0)
        torch.testing.assert_close(compiled.global_embedding(x), got[1], rtol=0, atol=0)


def test_openvino_ir_is_saved_once_per_weights_and_size():
    from socialwm.encoders.runtime import ir_cache_dir

    enc = make_encoder(EncoderConfig(image_size=64, device="cpu", runtime="openvino"))
    path = ir_cache_dir(enc)
    assert (path / "model.xml").is_file() and (path / "model.bin").is_file()
    assert enc.weights_sha256[:16] in path.name and "64px" in path.name
    stamp = (path / "model.bin").stat().st_mtime_ns
    make_encoder(EncoderConfig(image_size=64, device="cpu", runtime="openvino"))  # reads it back
    assert (path / "model.bin").stat().st_mtime_ns == stamp
    assert ir_cache_dir(EfficientNetLite0Encoder(tokens=4, image_size=64, pretrained=False)) is None


def test_runtime_is_validated():
    with pytest.raises(ValueError, match="runtime"):
        EncoderConfig(runtime="tensorrt")
    enc = EfficientNetLite0Encoder(tokens=4, image_size=64, pretrained=False)
    with pytest.raises(ValueError, match="runtime"):
        enc.use_runtime("onnxruntime")
