"""CVAE trajectory proposer (stage 04): the paper's claims about G_theta at toy scale.

Synthetic collect / encode-cache files come from tests/test_wm.py's `write_synthetic`; the frozen
world model is a randomly initialised one (the CVAE only needs its projector, `encode`).
"""
from dataclasses import replace

import numpy as np
import pytest
import torch
from test_wm import HIGH, LOW, write_synthetic

from socialwm.cvae.config import CVAEConfig, TrainCVAEConfig
from socialwm.cvae.data import Contexts
from socialwm.cvae.model import CVAE, load_cvae
from socialwm.cvae.train import train_cvae
from socialwm.kinematics import integrate_chunk
from socialwm.wm.config import WorldModelConfig
from socialwm.wm.data import open_split
from socialwm.wm.model import WorldModel

WM = WorldModelConfig(tokens=4, dim=16, layers=1, heads=2, history_len=3, horizon_len=3, action_emb_dim=8,
                      id_hidden=16, id_token_dim=4)
SMALL = CVAEConfig(latent_dim=4, hidden=64, layers=2)
FAST = TrainCVAEConfig(epochs=3, windows_per_epoch=256, batch_size=32, lr=3e-3, beta=0.1, val_windows=64, eval_k=4,
                       num_threads=1, progress=False)
LOW_T, HIGH_T = torch.tensor(LOW, dtype=torch.float32), torch.tensor(HIGH, dtype=torch.float32)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("cvae")
    collect_dir, cache_dir = write_synthetic(root, train_episodes=40, val_episodes=8, frames=24, tokens=4, dim=24,
                                             seed=2)
    torch.manual_seed(0)
    WorldModel(WM, token_dim=24, cache_tokens=4, action_low=LOW, action_high=HIGH).save(root / "wm.pt")
    return collect_dir, cache_dir, root / "wm.pt"


def _fit(model: CVAE, make_batch, steps: int, beta: float, lr: float = 3e-3) -> None:
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    for _ in range(steps):
        z, a_hist, chunk = make_batch(128)
        loss = model(z, a_hist, chunk, beta)["loss"]
        opt.zero_grad()
        loss.backward()
        opt.step()
    model.eval()


def test_training_lowers_the_loss_and_writes_the_stage_files(data, tmp_path):
    res = train_cvae(*data, tmp_path, SMALL, replace(FAST, epochs=5, windows_per_epoch=512))
    hist = res["history"]
    assert res["complete"] and len(hist) == 5
    assert hist[-1]["train"]["l1"] < hist[0]["train"]["l1"]
    assert hist[-1]["val"]["loss"] < hist[0]["val"]["loss"]
    for name in ("model.pt", "checkpoint.pt", "history.json"):
        assert (tmp_path / name).is_file()
    ev = res["evaluation"]
    assert ev["k"] == 4 and set(ev["recon_l1_physical"]) == {"fwd_m", "lat_m", "yaw_rad"}
    assert ev["best_of_k_l1"] <= ev["sample_l1"] and ev["diversity_pairwise_l2"] > 0
    assert res["examples"]["samples"].shape[1:] == (4, 3, 3)
    model = load_cvae(tmp_path / "model.pt")
    assert (model.history_len, model.horizon_len) == (3, 3)     # T and H are the world model's


def test_samples_have_the_planners_shape_and_stay_inside_the_action_bounds():
    torch.manual_seed(0)
    model = CVAE(SMALL, tokens=4, dim=16, history_len=3, horizon_len=5, action_low=LOW, action_high=HIGH).eval()
    for p in model.decoder.parameters():        # a wild decoder: raw outputs far outside [-1, 1]
        torch.nn.init.normal_(p, std=1.0)
    z, a_hist = torch.randn(6, 4, 16), LOW_T + (HIGH_T - LOW_T) * torch.rand(6, 2, 3)
    s = model.sample(z, a_hist, k=8)
    assert s.shape == (6, 8, 5, 3)
    assert bool((s >= LOW_T).all() and (s <= HIGH_T).all())
    assert ((s == LOW_T) | (s == HIGH_T)).any()                 # clipped, not squashed away from the bounds
    gen = lambda: torch.Generator().manual_seed(3)
    with_mode = model.sample(z, a_hist, k=8, include_mean=True, generator=gen())
    mode = model.actions.denormalize(model.decode(torch.zeros(6, SMALL.latent_dim),
                                                  model.condition(z, a_hist)).clamp(-1, 1))
    assert torch.allclose(with_mode[:, 0], mode, atol=1e-6)
    assert torch.equal(model.sample(z, a_hist, 8, generator=gen()), model.sample(z, a_hist, 8, generator=gen()))
    # episode start: a short history is the same as a NaN-padded one
    short, padded = a_hist[:, 1:], torch.cat([torch.full((6, 1, 3), float("nan")), a_hist[:, 1:]], dim=1)
    assert torch.equal(model.sample(z, short, 4, generator=gen()), model.sample(z, padded, 4, generator=gen()))
    assert model.sample(z, a_hist[:, :0], 4).shape == (6, 4, 5, 3)


def test_when_the_condition_determines_the_chunk_the_cvae_recovers_it():
    torch.manual_seed(0)
    model = CVAE(SMALL, tokens=4, dim=16, history_len=3, horizon_len=4, action_low=LOW, action_high=HIGH)

    def batch(n):  # step h of the chunk is read off token h of z_t (tokens already layer-normalised)
        z = torch.nn.functional.layer_norm(torch.randn(n, 4, 16), (16,))
        chunk = model.actions.denormalize(0.9 * torch.tanh(z[..., :3]))
        return z, LOW_T + (HIGH_T - LOW_T) * torch.rand(n, 2, 3), chunk

    _fit(model, batch, 600, beta=0.5)
    z, a_hist, chunk = batch(256)
    target = model.actions.normalize(chunk)
    recon = model.actions.normalize(model.reconstruct(z, a_hist, chunk))
    samples = model.actions.normalize(model.sample(z, a_hist, 8))
    assert (recon - target).abs().mean() < 0.1                  # 5% of the [-1, 1] range of each axis
    assert (samples - target[:, None]).abs().mean() < 0.1       # the prior's samples land on it too


def test_two_behaviours_in_one_context_give_candidates_of_both():
    """Same condition, the data proceeds straight or turns left: the K prior samples cover both."""
    torch.manual_seed(0)
    model = CVAE(SMALL, tokens=4, dim=16, history_len=3, horizon_len=4, action_low=LOW, action_high=HIGH)
    proceed = torch.tensor([0.25, 0.0, 0.0]).expand(4, 3)
    turn = torch.tensor([0.0, 0.0, 0.35]).expand(4, 3)
    z0 = torch.randn(1, 4, 16)

    def batch(n):
        pick = torch.rand(n) < 0.5
        chunk = torch.where(pick[:, None, None], proceed, turn)
        return z0.expand(n, 4, 16), torch.zeros(n, 2, 3), chunk

    _fit(model, batch, 800, beta=0.05)
    s = model.sample(z0, torch.zeros(1, 2, 3), 16, generator=torch.Generator().manual_seed(0))[0]
    near = lambda ref: (model.actions.normalize(s) - model.actions.normalize(ref)).abs().mean(dim=(1, 2)) < 0.2
    assert near(proceed).any() and near(turn).any() and (near(proceed) | near(turn)).sum() >= 6
    end = integrate_chunk(s)[:, -1]
    assert end[:, 0].max() > 0.8 and end[:, 2].max() > 1.2      # one goes 1 m ahead, another turns ~80 deg


def test_contexts_pad_the_history_at_the_episode_start_and_never_cross_an_episode(data):
    shards = open_split(*data[:2], "train")
    ctx = Contexts(shards, history_len=3, horizon_len=3)
    for k, t, lo in ctx.index:
        ep = np.searchsorted(shards[k].ep_frame_start, t, side="right") - 1
        assert shards[k].ep_frame_start[ep] == lo and t + 3 < shards[k].ep_frame_start[ep + 1]
    first = np.nonzero(ctx.index[:, 1] == ctx.index[:, 2])[0][:1]
    b = ctx.batch(first)
    assert torch.isnan(b["a_hist"]).all()                      # nothing before the first frame
    k, t, _ = ctx.index[first[0] + 1]
    b = ctx.batch(np.array([first[0] + 1]))
    assert (torch.isnan(b["a_hist"][0, 0]).all()
            and torch.equal(b["a_hist"][0, 1], torch.from_numpy(shards[k].nominal[t - 1])))
    assert torch.equal(b["chunk"][0], torch.from_numpy(shards[k].nominal[t:t + 3]))


def test_save_and_load_roundtrip_and_clear_errors(tmp_path):
    torch.manual_seed(0)
    model = CVAE(SMALL, tokens=4, dim=16, history_len=3, horizon_len=4, action_low=LOW, action_high=HIGH).eval()
    model.save(tmp_path / "cvae.pt", note="x")
    again = load_cvae(tmp_path / "cvae.pt")
    z, a_hist = torch.randn(3, 4, 16), torch.zeros(3, 2, 3)
    gen = lambda: torch.Generator().manual_seed(1)
    assert torch.equal(model.sample(z, a_hist, 5, generator=gen()), again.sample(z, a_hist, 5, generator=gen()))
    assert again.cfg == SMALL and again.extra == {"note": "x"} and not again.training
    with pytest.raises(FileNotFoundError, match="stage 04"):
        load_cvae(tmp_path / "missing.pt")
    (tmp_path / "torn.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="stage 04"):
        load_cvae(tmp_path / "torn.pt")
    WorldModel(WM, token_dim=24, cache_tokens=4).save(tmp_path / "wm.pt")
    with pytest.raises(ValueError, match="stage 04"):
        load_cvae(tmp_path / "wm.pt")                            # a world model is not a CVAE


def test_interrupted_and_resumed_training_ends_where_an_uninterrupted_run_does(data, tmp_path):
    straight = train_cvae(*data, tmp_path / "a", SMALL, FAST)
    first = train_cvae(*data, tmp_path / "b", SMALL, FAST, stop_after_epoch=1)
    assert not first["complete"] and not (tmp_path / "b" / "model.pt").exists()
    resumed = train_cvae(*data, tmp_path / "b", SMALL, FAST)
    a = torch.load(straight["model_path"], weights_only=False)["state_dict"]
    b = torch.load(resumed["model_path"], weights_only=False)["state_dict"]
    assert all(torch.equal(a[k], b[k]) for k in a)
    untimed = lambda hist: [{k: v for k, v in h.items() if k != "seconds"} for h in hist]
    assert untimed(straight["history"]) == untimed(resumed["history"])
    assert straight["evaluation"] == resumed["evaluation"]


def test_bad_config_and_mismatched_world_model_fail_with_a_clear_message(data, tmp_path):
    with pytest.raises(ValueError, match="latent_dim"):
        CVAEConfig(latent_dim=0)
    with pytest.raises(ValueError, match="device"):
        TrainCVAEConfig(device="tpu")
    with pytest.raises(ValueError, match="beta"):
        TrainCVAEConfig(beta=-1.0)
    with pytest.raises(FileNotFoundError, match="stage 03"):
        train_cvae(*data[:2], tmp_path / "no_wm.pt", tmp_path, SMALL, FAST)
    wider = (tuple(LOW), (0.5, 0.1, 0.35))                       # sim.robot bounds the world model was not trained with
    with pytest.raises(ValueError, match="stage 03"):
        train_cvae(*data, tmp_path, SMALL, FAST, action_bounds=wider)
