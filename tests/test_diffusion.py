"""Diffusion Policy proposer (the planners ablation): a 1-D conditional UNet denoiser with a DDIM
sampler over H-step chunks, trained on the CVAE's contexts, at toy scale.

Synthetic collect / encode-cache files come from tests/test_wm.py's `write_synthetic`; the frozen
world model is a randomly initialised one (the proposer only needs its projector, `encode`).
"""
import logging
from dataclasses import replace

import pytest
import torch
from test_wm import HIGH, LOW, write_synthetic

from socialwm.cvae.config import CVAEConfig
from socialwm.cvae.model import CVAE
from socialwm.diffusion.config import DiffusionConfig, TrainDiffusionConfig
from socialwm.diffusion.model import (
    ConditionalUNet1D,
    DiffusionPolicy,
    DiffusionProposer,
    ddim_timesteps,
    load_diffusion,
)
from socialwm.diffusion.train import train_diffusion
from socialwm.wm.config import WorldModelConfig
from socialwm.wm.model import WorldModel

WM = WorldModelConfig(tokens=4, dim=16, layers=1, heads=2, history_len=3, horizon_len=3, action_emb_dim=8,
                      id_hidden=16, id_token_dim=4)
TINY = DiffusionConfig(channels=(16, 32), kernel_size=3, n_groups=4, cond_dim=32, cond_layers=1, time_emb_dim=16,
                       train_steps=50, inference_steps=8)
FAST = TrainDiffusionConfig(epochs=2, windows_per_epoch=128, batch_size=32, lr=3e-3, val_windows=32, eval_k=4,
                            num_threads=1, progress=False)
LOW_T, HIGH_T = torch.tensor(LOW, dtype=torch.float32), torch.tensor(HIGH, dtype=torch.float32)


def _policy(h=4, cfg=TINY, history_len=3):
    return DiffusionPolicy(cfg, tokens=4, dim=16, history_len=history_len, horizon_len=h, action_low=LOW,
                           action_high=HIGH)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("diffusion")
    collect_dir, cache_dir = write_synthetic(root, train_episodes=16, val_episodes=4, frames=24, tokens=4, dim=24,
                                             seed=2)
    torch.manual_seed(0)
    WorldModel(WM, token_dim=24, cache_tokens=4, action_low=LOW, action_high=HIGH).save(root / "wm.pt")
    return collect_dir, cache_dir, root / "wm.pt"


@pytest.mark.parametrize("h", [1, 2, 3, 4, 8])
@pytest.mark.parametrize("channels", [(16,), (16, 32), (16, 32, 64)])
def test_the_unet_denoises_chunks_of_any_horizon(h, channels):
    net = ConditionalUNet1D(replace(TINY, channels=channels))
    x, t, c = torch.randn(5, h, 3), torch.randint(0, 50, (5,)), torch.randn(5, TINY.cond_dim)
    out = net(x, t, c)
    assert out.shape == (5, h, 3) and torch.isfinite(out).all()
    out.square().mean().backward()                                 # every parameter takes part
    assert all(p.grad is not None for p in net.parameters())


def test_the_schedule_runs_from_data_to_noise_and_ddim_starts_at_pure_noise():
    for schedule in ("squaredcos", "linear"):
        abar = _policy(cfg=replace(TINY, beta_schedule=schedule)).alphas_cumprod
        assert abar[0] > 0.99 and abar[-1] < 0.01 and bool((abar[1:] < abar[:-1]).all())
    steps = ddim_timesteps(100, 10)
    assert steps[0] == 99 and steps[-1] == 9 and steps == sorted(steps, reverse=True)
    assert ddim_timesteps(50, 50) == list(range(49, -1, -1))


def test_samples_have_the_planners_shape_stay_inside_the_bounds_and_are_reproducible():
    torch.manual_seed(0)
    model = _policy(h=5).eval()
    z, a_hist = torch.randn(6, 4, 16), LOW_T + (HIGH_T - LOW_T) * torch.rand(6, 2, 3)
    s = model.sample(z, a_hist, k=8)
    assert s.shape == (6, 8, 5, 3)
    assert bool((s >= LOW_T).all() and (s <= HIGH_T).all())
    gen = lambda: torch.Generator().manual_seed(3)
    assert torch.equal(model.sample(z, a_hist, 8, generator=gen()), model.sample(z, a_hist, 8, generator=gen()))
    assert not torch.equal(model.sample(z, a_hist, 8, generator=gen()), model.sample(z, a_hist, 8))
    # episode start: a short history is the same as a NaN-padded one (the CVAE's padding)
    short, padded = a_hist[:, 1:], torch.cat([torch.full((6, 1, 3), float("nan")), a_hist[:, 1:]], dim=1)
    assert torch.equal(model.sample(z, short, 4, generator=gen()), model.sample(z, padded, 4, generator=gen()))
    assert model.sample(z, a_hist[:, :0], 4, steps=2).shape == (6, 4, 5, 3)
    prop = DiffusionProposer(model, history_len=3).propose(torch.randn(3, 4, 16), a_hist[0, :1], 8)
    assert prop.shape == (8, 5, 3)


def test_the_condition_encoder_pads_the_history_as_the_cvae_does():
    torch.manual_seed(0)
    model = _policy()
    cvae = CVAE(CVAEConfig(latent_dim=2, hidden=8, layers=1), 4, 16, 3, 4, LOW, HIGH)
    a_hist = torch.tensor([[[float("nan")] * 3, [0.2, -0.05, 0.3]]])
    assert torch.equal(model.condition.history_features(a_hist), cvae.history_features(a_hist))


def test_when_the_condition_determines_the_chunk_the_trained_sampler_reproduces_it():
    """Step h of the chunk is read off token h of z_t: after a short training the DDIM samples land
    near it, where the untrained sampler's do not, and far nearer than to another context's chunk."""
    torch.manual_seed(0)
    model = _policy(h=4, cfg=replace(TINY, cond_dim=64))
    gen = torch.Generator().manual_seed(1)

    def batch(n):
        z = torch.nn.functional.layer_norm(torch.randn(n, 4, 16, generator=gen), (16,))
        return z, torch.zeros(n, 2, 3), model.actions.denormalize(0.8 * torch.tanh(z[..., :3]))

    def sample_error():
        model.eval()
        z, a_hist, chunk = batch(128)
        s = model.actions.normalize(model.sample(z, a_hist, 4, generator=torch.Generator().manual_seed(0)))
        target = model.actions.normalize(chunk)[:, None]
        return float((s - target).abs().mean()), float((s - target.roll(1, dims=0)).abs().mean())

    before, _ = sample_error()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3)
    model.train()
    for _ in range(300):
        loss = model(*batch(128))["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    after, other_context = sample_error()
    assert after < 0.3 and after < 0.35 * before, (before, after)   # 0.3 = 15% of an axis's [-1, 1] range
    assert after < 0.6 * other_context, (after, other_context)       # it uses the condition, not just the marginal


def test_save_and_load_roundtrip_and_clear_errors(tmp_path):
    torch.manual_seed(0)
    model = _policy().eval()
    model.save(tmp_path / "diffusion.pt", note="x")
    again = load_diffusion(tmp_path / "diffusion.pt")
    z, a_hist = torch.randn(3, 4, 16), torch.zeros(3, 2, 3)
    gen = lambda: torch.Generator().manual_seed(1)
    assert torch.equal(model.sample(z, a_hist, 5, generator=gen()), again.sample(z, a_hist, 5, generator=gen()))
    assert again.cfg == TINY and again.extra == {"note": "x"} and not again.training
    with pytest.raises(FileNotFoundError, match="Diffusion Policy checkpoint missing"):
        load_diffusion(tmp_path / "missing.pt")
    (tmp_path / "torn.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="corrupt or incompatible Diffusion Policy"):
        load_diffusion(tmp_path / "torn.pt")
    CVAE(CVAEConfig(latent_dim=2, hidden=8, layers=1), 4, 16, 3, 4, LOW, HIGH).save(tmp_path / "cvae.pt")
    with pytest.raises(ValueError, match="corrupt or incompatible Diffusion Policy"):
        load_diffusion(tmp_path / "cvae.pt")                         # a CVAE is not a diffusion policy


def test_bad_configs_fail_with_a_clear_message():
    with pytest.raises(ValueError, match="n_groups"):
        DiffusionConfig(channels=(12, 32), n_groups=8)
    with pytest.raises(ValueError, match="kernel_size"):
        DiffusionConfig(kernel_size=4)
    with pytest.raises(ValueError, match="inference_steps"):
        DiffusionConfig(train_steps=10, inference_steps=20)
    with pytest.raises(ValueError, match="beta_schedule"):
        DiffusionConfig(beta_schedule="cosine")
    with pytest.raises(ValueError, match="device"):
        TrainDiffusionConfig(device="tpu")
    assert DiffusionConfig(channels=[64, 128]).channels == (64, 128)  # a YAML list becomes the tuple


def test_training_lowers_the_loss_writes_the_files_and_resumes_where_it_stopped(data, tmp_path):
    straight = train_diffusion(*data, tmp_path / "a", TINY, FAST)
    hist = straight["history"]
    assert straight["complete"] and len(hist) == 2 and hist[-1]["val"]["loss"] < hist[0]["val"]["loss"]
    for name in ("model.pt", "checkpoint.pt", "history.json", "summary.json"):
        assert (tmp_path / "a" / name).is_file()
    ev = straight["evaluation"]
    assert ev["k"] == 4 and ev["best_of_k_l1"] <= ev["sample_l1"] and ev["diversity_pairwise_l2"] > 0
    assert ev["sample_latency_ms"] > 0 and straight["examples"]["samples"].shape[1:] == (4, 3, 3)
    model = load_diffusion(tmp_path / "a" / "model.pt")
    assert (model.history_len, model.horizon_len) == (3, 3)         # T and H are the world model's
    first = train_diffusion(*data, tmp_path / "b", TINY, FAST, stop_after_epoch=1)
    assert not first["complete"] and not (tmp_path / "b" / "model.pt").exists()
    resumed = train_diffusion(*data, tmp_path / "b", TINY, FAST)
    a = torch.load(straight["model_path"], weights_only=False)["state_dict"]
    b = torch.load(resumed["model_path"], weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    untimed = lambda h: [{k: v for k, v in e.items() if k != "seconds"} for e in h]
    assert untimed(straight["history"]) == untimed(resumed["history"])


def test_smoke_on_the_test_profile_artifacts(chain, tmp_path):
    art = chain[0] / "artifacts" / "test"                   # the session's test-profile chain (conftest.py)
    res = train_diffusion(art / "collect", art / "encode_cache", art / "train_wm" / "social_wm" / "model.pt",
                          tmp_path, TINY, replace(FAST, epochs=1, windows_per_epoch=64, val_windows=16), progress=False,
                          log=logging.getLogger("test_diffusion"))
    assert res["complete"] and (tmp_path / "summary.json").is_file()
    assert res["examples"]["samples"].shape[1] == 4
