"""World model (stage 03): the paper's claims at toy scale, on synthetic shards.

The synthetic data (`write_synthetic`): a robot drives a 10 m room with a few slowly moving
pedestrians under the keep-out gate (a command whose translation would bring the robot within
`gate_m` of a pedestrian keeps only its yaw: blocked). The "frozen encoder" is a fixed random map
of what a camera would see: Fourier features of the robot pose plus, per token (an angular
sector of the view), how close the nearest pedestrian there is. Files follow the layout of
socialwm/collect.py and socialwm/encode_cache.py.
"""
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from socialwm.sim.config import RobotConfig
from socialwm.wm.config import TrainWMConfig, WorldModelConfig
from socialwm.wm.data import Windows, open_split
from socialwm.wm.diagnostic import auroc, run_diagnostic
from socialwm.wm.model import WorldModel, load_world_model
from socialwm.wm.sigreg import SIGReg
from socialwm.wm.train import gaussian_nll, train_world_models

LOW, HIGH = np.array(RobotConfig().action_low), np.array(RobotConfig().action_high)   # the default robot's


def _episode(rng, frames, n_humans, gate_m):
    pose = np.array([rng.uniform(2, 8), rng.uniform(2, 8), rng.uniform(-np.pi, np.pi)])
    humans = rng.uniform(1, 9, (n_humans, 2))
    h_vel = rng.normal(0, 0.05, (n_humans, 2))
    robot, nominal, realized, blocked, hum = [], [], [], [], []
    cmd = np.zeros(3)
    for t in range(frames):
        robot.append(pose.copy())
        hum.append(humans.copy())
        if t % 4 == 0:  # chunked behaviour: mostly forward, sometimes toward a pedestrian
            cmd = np.array([rng.uniform(0.05, 0.25), rng.uniform(-0.05, 0.05), rng.uniform(-0.3, 0.3)])
            if n_humans and rng.random() < 0.5:
                d = humans[rng.integers(n_humans)] - pose[:2]
                cmd[2] = np.clip(np.arctan2(d[1], d[0]) - pose[2], -0.35, 0.35)
            if rng.random() < 0.1:
                cmd[:2] = 0
        a = np.clip(cmd + rng.normal(0, 0.01, 3), LOW, HIGH)
        if t == frames - 1:
            nominal.append(np.zeros(3)), realized.append(np.zeros(3)), blocked.append(False)
            break
        c, s = np.cos(pose[2]), np.sin(pose[2])
        step_xy = np.array([c * a[0] - s * a[1], s * a[0] + c * a[1]])
        nxt = pose[:2] + step_xy
        cut = (bool(n_humans) and bool((np.linalg.norm(humans - nxt, axis=1) < gate_m).any())
               and np.abs(a[:2]).sum() > 1e-3)
        r = a.copy()
        if cut:
            r[:2] = 0.0
            step_xy = np.zeros(2)
        pose = np.array([*(np.clip(pose[:2] + step_xy, 0.5, 9.5)),
                         np.arctan2(np.sin(pose[2] + a[2]), np.cos(pose[2] + a[2]))])
        nominal.append(a), realized.append(r), blocked.append(cut)
        humans = np.clip(humans + h_vel, 0.5, 9.5)
    return (np.array(robot), np.array(nominal), np.array(realized), np.array(blocked), np.array(hum))


def _features(robot, humans, tokens, dim, proj, fourier):
    """robot (F,3), humans (F,N,2) -> (F, tokens, dim) float16."""
    f = len(robot)
    pose_in = np.stack([robot[:, 0], robot[:, 1], np.cos(robot[:, 2]), np.sin(robot[:, 2])], 1)
    phi = np.cos(pose_in @ fourier[0] + fourier[1])                         # (F, P)
    sector = np.zeros((f, tokens))
    if humans.shape[1]:
        rel = humans - robot[:, None, :2]
        dist = np.linalg.norm(rel, axis=-1)
        ang = np.arctan2(rel[..., 1], rel[..., 0]) - robot[:, None, 2]
        ang = (ang + np.pi) % (2 * np.pi) - np.pi
        idx = np.clip(((ang + np.pi / 2) / np.pi * tokens).astype(int), 0, tokens - 1)
        vis = np.abs(ang) < np.pi / 2
        close = np.exp(-dist / 1.5) * vis
        for n in range(humans.shape[1]):
            np.maximum.at(sector, (np.arange(f), idx[:, n]), close[:, n])
    x = np.concatenate([np.repeat(phi[:, None, :], tokens, 1), sector[..., None] * 3.0], -1)  # (F, M, P+1)
    out = np.einsum("fmp,mpc->fmc", x, proj)
    return out.astype(np.float16)


def write_synthetic(root, train_episodes=12, val_episodes=6, frames=24, tokens=4, dim=32, max_humans=3,
                    episodes_per_shard=4, gate_m=0.8, seed=0):
    """Write root/collect/{shards.json, shards/*.npz} and root/encode_cache/{tokens,global,manifest.json}."""
    root = Path(root)
    rng = np.random.default_rng(seed)
    fourier = (rng.normal(0, 1.0, (4, 48)), rng.uniform(0, 2 * np.pi, 48))
    proj = rng.normal(0, 1 / np.sqrt(49), (tokens, 49, dim))
    (root / "collect" / "shards").mkdir(parents=True, exist_ok=True)
    (root / "encode_cache" / "tokens").mkdir(parents=True, exist_ok=True)
    (root / "encode_cache" / "global").mkdir(parents=True, exist_ok=True)
    entries, cache_entries, ep_id, start = [], [], 0, 0
    plan = [("train", train_episodes), ("val", val_episodes)]
    k = 0
    for split, n_ep in plan:
        for lo in range(0, n_ep, episodes_per_shard):
            eps = [_episode(rng, frames, int(rng.integers(1, max_humans + 1)), gate_m)
                   for _ in range(min(episodes_per_shard, n_ep - lo))]
            n_h = np.array([e[4].shape[1] for e in eps])
            f_tot = sum(len(e[0]) for e in eps)
            humans = np.full((f_tot, max_humans, 2), np.nan, np.float32)
            ep_start = np.concatenate([[0], np.cumsum([len(e[0]) for e in eps])])
            for i, e in enumerate(eps):
                humans[ep_start[i]:ep_start[i + 1], :e[4].shape[1]] = e[4]
            cat = lambda j, eps=eps: np.concatenate([e[j] for e in eps]).astype(np.float32)
            has_next = np.ones(f_tot, bool)
            has_next[ep_start[1:] - 1] = False
            name = f"shards/shard_{k:05d}.npz"
            np.savez(root / "collect" / name, robot=cat(0), nominal=cat(1), realized=cat(2),
                     blocked=np.concatenate([e[3] for e in eps]), has_next=has_next, humans=humans,
                     ep_frame_start=ep_start, n_humans=n_h, scene=np.array([f"{split}_s{lo}"] * len(eps)),
                     episode_id=np.arange(ep_id, ep_id + len(eps)), split=np.array([split] * len(eps)))
            feats = np.concatenate([_features(e[0], e[4], tokens, dim, proj, fourier) for e in eps])
            np.save(root / "encode_cache" / "tokens" / f"shard_{k:05d}.npy", feats)
            np.save(root / "encode_cache" / "global" / f"shard_{k:05d}.npy", feats.mean(1).astype(np.float16))
            entries.append({"file": name, "split": split, "episodes": len(eps), "frames": int(f_tot),
                            "sha256": f"syn{k}"})
            cache_entries.append({"file": f"tokens/shard_{k:05d}.npy", "global_file": f"global/shard_{k:05d}.npy",
                                  "frames": int(f_tot), "frame_start": start, "source": name,
                                  "source_sha256": f"syn{k}", "episodes": len(eps),
                                  "ep_frame_start": ep_start.tolist()})
            ep_id, start, k = ep_id + len(eps), start + f_tot, k + 1
    (root / "collect" / "shards.json").write_text(json.dumps({"shards": entries}))
    manifest = {"encoder": "synthetic", "weights": {"file": "none", "sha256": "0" * 64}, "frames": start,
                "tokens": tokens, "dim": dim, "dtype": "float16", "image_size": 0, "shards": cache_entries}
    (root / "encode_cache" / "manifest.json").write_text(json.dumps(manifest))
    return root / "collect", root / "encode_cache"


TINY = WorldModelConfig(tokens=4, dim=32, layers=1, heads=2, history_len=3, horizon_len=3, action_emb_dim=16,
                        id_hidden=64, id_token_dim=8)
FAST = TrainWMConfig(pretrain_epochs=2, joint_epochs=1, batch_size=16, lr=2e-3, sigreg_projections=32,
                     val_windows=64, windows_per_epoch=128, num_threads=1, progress=False)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    root = tmp_path_factory.mktemp("wm")
    return write_synthetic(root, train_episodes=8, val_episodes=4, frames=20, tokens=4, dim=24, seed=1)


def test_sigreg_is_near_zero_on_gaussian_samples_and_large_on_collapsed_ones():
    torch.manual_seed(0)
    reg = SIGReg(projections=128, knots=17, t_max=3.0)
    gaussian = reg(torch.randn(4, 1024, 32)).item()
    collapsed = reg(torch.zeros(4, 1024, 32)).item()
    shrunk = reg(0.05 * torch.randn(4, 1024, 32)).item()
    shifted = reg(torch.randn(4, 1024, 32) + 2.0).item()
    assert gaussian < 2.0                       # O(1): N x the O(1/N) sampling noise of the empirical CF
    assert collapsed > 100 * gaussian and shrunk > 100 * gaussian and shifted > 100 * gaussian


def test_sigreg_gradient_pulls_a_collapsed_embedding_apart():
    z = (0.01 * torch.randn(512, 16)).requires_grad_()
    opt = torch.optim.Adam([z], lr=0.02)
    reg, gen = SIGReg(projections=64), torch.Generator().manual_seed(0)
    before = reg(z, gen).item()
    for _ in range(200):
        opt.zero_grad()
        reg(z, gen).backward()
        opt.step()
    assert reg(z.detach(), gen).item() < 0.2 * before
    assert z.std().item() > 0.3


def test_predictor_is_causal_across_frames_and_rollout_shapes():
    torch.manual_seed(0)
    model = WorldModel(TINY, token_dim=24, cache_tokens=4).eval()
    for p in model.parameters():  # zero-init heads would hide the dependence; randomise every weight
        torch.nn.init.normal_(p, std=0.1)
    z = model.encode(torch.randn(2, 3, 4, 24))
    a = torch.rand(2, 3, 3) * 0.1
    out = model.predict(z, a)
    z2, a2 = z.clone(), a.clone()
    z2[:, 2] += 1.0
    a2[:, 2] += 0.05
    out2 = model.predict(z2, a2)
    assert torch.allclose(out[:, :2], out2[:, :2], atol=1e-6)      # the future never leaks back
    assert not torch.allclose(out[:, 2], out2[:, 2])
    fut = model.rollout(z, a[:, :2], torch.rand(5 * 2, 4, 3)[:2])
    assert fut.shape == (2, 4, 4, 32)
    k = 8  # K candidates batched on B from one context
    fut = model.rollout(z[:1].expand(k, -1, -1, -1), a[:1, :2].expand(k, -1, -1), torch.rand(k, 5, 3))
    assert fut.shape == (k, 5, 4, 32)
    mean, log_var = model.inverse(z[:, 0], z[:, 1])
    assert mean.shape == log_var.shape == (2, 3)
    assert model.residual(a[:, 0], z[:, 0], z[:, 1]).shape == (2,)


def test_action_normaliser_maps_bounds_to_unit_interval():
    model = WorldModel(TINY, token_dim=24, cache_tokens=4, action_low=LOW, action_high=HIGH)
    a = torch.tensor(np.stack([LOW, HIGH]), dtype=torch.float32)
    assert torch.allclose(model.actions.normalize(a), torch.tensor([[-1.0] * 3, [1.0] * 3]))
    assert torch.allclose(model.actions.denormalize(model.actions.normalize(a)), a)


def test_id_head_recovers_a_known_action_from_a_synthetic_latent_transition():
    """z_{t+1} = z_t + B a: the realizable action is a linear function of the latent motion."""
    torch.manual_seed(0)
    model = WorldModel(TINY, token_dim=24, cache_tokens=4, action_low=LOW, action_high=HIGH)
    basis = torch.randn(3, 4, 32)
    opt = torch.optim.Adam(model.inverse_dynamics.parameters(), lr=3e-3)
    low, high = torch.tensor(LOW, dtype=torch.float32), torch.tensor(HIGH, dtype=torch.float32)

    def sample(n):
        a = low + (high - low) * torch.rand(n, 3)
        z = torch.randn(n, 4, 32)
        return a, z, z + torch.einsum("na,amd->nmd", model.actions.normalize(a), basis)

    for _ in range(400):
        a, z, zn = sample(256)
        mean, log_var = model.inverse_normalized(z, zn)
        loss = gaussian_nll(model.actions.normalize(a), mean, log_var).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    a, z, zn = sample(512)
    with torch.no_grad():
        mean, _ = model.inverse(z, zn)
    err = (mean - a).abs() / (high - low)
    assert err.mean().item() < 0.05                               # under 5% of each axis's range
    assert model.residual(a, z, zn).mean().item() < 0.15          # nominal == realized: small residual


def test_tiny_model_lowers_its_loss(data, tmp_path):
    cfg = replace(FAST, pretrain_epochs=4, variants=("social_wm",), joint_epochs=1, windows_per_epoch=256)
    res = train_world_models(*data, tmp_path, TINY, cfg, LOW, HIGH)
    hist = res["pretrain"]["history"]
    first, last = hist[0]["train"], hist[-1]["train"]
    assert last["loss"] < first["loss"]
    assert hist[-1]["val"]["loss"] < hist[0]["val"]["loss"]
    assert res["social_wm"]["history"][-1]["train"]["id"] < 1.0
    model = load_world_model(tmp_path / "social_wm" / "model.pt")
    assert model.cfg == TINY and (tmp_path / "social_wm" / "history.json").is_file()
    summary, _ = run_diagnostic(model, open_split(*data, "val", with_humans=True))
    for key in ("auroc", "resid_blocked_mean", "resid_free_mean", "id_mae_free", "n_transitions", "n_episodes"):
        assert key in summary
    assert set(summary["auroc"]) == {"all", "easy", "hard"}
    assert summary["n_episodes"] == 4


def test_interrupted_and_resumed_training_ends_where_an_uninterrupted_run_does(data, tmp_path):
    cfg = replace(FAST, joint_epochs=2)
    straight = train_world_models(*data, tmp_path / "a", TINY, cfg, LOW, HIGH)
    first = train_world_models(*data, tmp_path / "b", TINY, cfg, LOW, HIGH, stop_after_epoch=1)
    assert not first["pretrain"]["complete"]
    second = train_world_models(*data, tmp_path / "b", TINY, cfg, LOW, HIGH,
                                stop_after_epoch=1)  # pretrain done, variants stop
    assert second["pretrain"]["complete"] and not second["latent_wm"]["complete"]
    resumed = train_world_models(*data, tmp_path / "b", TINY, cfg, LOW, HIGH)
    for variant in ("latent_wm", "social_wm"):
        a = torch.load(straight[variant]["model_path"], weights_only=False)["state_dict"]
        b = torch.load(resumed[variant]["model_path"], weights_only=False)["state_dict"]
        assert all(torch.equal(a[k], b[k]) for k in a), variant
        assert straight[variant]["history"][-1]["val"] == resumed[variant]["history"][-1]["val"]


def test_windows_never_cross_episode_boundaries(data):
    shards = open_split(*data, "train")
    w = Windows(shards, 6)
    for k, start in w.index:
        ep = np.searchsorted(shards[k].ep_frame_start, start, side="right") - 1
        assert start + 6 <= shards[k].ep_frame_start[ep + 1]
    b = w.batch(np.arange(5))
    assert b["tokens"].shape == (5, 6, 4, 24) and b["nominal"].shape == (5, 5, 3)


def test_auroc_matches_pairwise_definition():
    rng = np.random.default_rng(0)
    s = np.round(rng.normal(size=300), 1)  # ties on purpose
    y = rng.random(300) < 0.3
    pairs = (s[y][:, None] > s[~y][None, :]).mean() + 0.5 * (s[y][:, None] == s[~y][None, :]).mean()
    assert auroc(s, y) == pytest.approx(pairs)
    assert auroc(s, np.zeros(300, bool)) is None


def test_bad_config_and_missing_checkpoint_fail_with_a_clear_message(tmp_path):
    with pytest.raises(ValueError, match="heads"):
        WorldModelConfig(dim=30, heads=4)
    with pytest.raises(ValueError, match="variants"):
        TrainWMConfig(variants=("social_wm", "nope"))
    with pytest.raises(FileNotFoundError, match="stage 03"):
        load_world_model(tmp_path / "missing.pt")


def test_action_use_is_one_for_an_action_blind_model_and_larger_for_one_that_uses_the_chunk(data):
    """The diagnostic's action use: rollouts with another rollout's chunk against their own chunk."""
    val = open_split(*data, "val", with_humans=True)
    blind = WorldModel(TINY, val[0].tokens.shape[-1], val[0].tokens.shape[1], LOW, HIGH).eval()
    torch.manual_seed(0)
    for p in blind.predictor.parameters():                       # a predictor that changes the latent ...
        p.data.normal_(0, 0.3)
    for p in blind.predictor.action_emb.parameters():            # ... without reading the action
        p.data.zero_()
    p_blind = run_diagnostic(blind, val)[0]["prediction_mse"]
    assert p_blind["action_use_h_step"] == pytest.approx(1.0, abs=1e-6)
    assert p_blind["other_chunk_per_step"] == pytest.approx(p_blind["per_step"], rel=1e-6)
    seeing = WorldModel(TINY, val[0].tokens.shape[-1], val[0].tokens.shape[1], LOW, HIGH).eval()
    torch.manual_seed(0)
    for p in seeing.predictor.parameters():
        p.data.normal_(0, 0.3)
    p_seeing = run_diagnostic(seeing, val)[0]["prediction_mse"]
    assert abs(p_seeing["action_use_h_step"] - 1.0) > 1e-3


def test_a_detached_imagined_id_term_trains_the_id_head_but_not_the_predictor(data):
    from socialwm.wm.train import Objective

    val = open_split(*data, "val")
    batch = Windows(val, TINY.history_len + TINY.horizon_len).batch(np.arange(8))
    grads = {}
    for detach in (False, True):
        torch.manual_seed(0)
        model = WorldModel(TINY, val[0].tokens.shape[-1], val[0].tokens.shape[1], LOW, HIGH)
        for p in model.predictor.parameters():            # a predictor whose output depends on its weights
            p.data.normal_(0, 0.1)
        cfg = replace(FAST, lambda_id_imagined=1.0, id_imagined_detach=detach)
        out = Objective(model, cfg, "joint")(batch["tokens"], batch["nominal"], batch["realized"])
        out["id_imagined"].backward()
        grads[detach] = (sum(float(p.grad.abs().sum()) for p in model.predictor.parameters() if p.grad is not None),
                         sum(float(p.grad.abs().sum()) for p in model.inverse_dynamics.parameters()))
    assert grads[False][0] > 0 and grads[True][0] == 0.0
    assert grads[False][1] > 0 and grads[True][1] > 0


def test_the_action_contrast_is_chance_for_an_action_blind_predictor_and_teaches_one_to_read_the_chunk(data):
    """lambda_act's InfoNCE: log(1 + N) with nothing won while the predictor ignores the actions (their
    embedding zero-initialised, AdaLN-zero), and a few optimiser steps on that term alone make the
    windows' own actions predict better than other windows' and than noisy copies of their own (the
    share above chance 1 / (1 + N)); without negatives the config is refused."""
    from socialwm.wm.train import Objective

    val = open_split(*data, "val")
    batch = Windows(val, TINY.history_len + TINY.horizon_len).batch(np.arange(16))
    torch.manual_seed(0)
    model = WorldModel(TINY, val[0].tokens.shape[-1], val[0].tokens.shape[1], LOW, HIGH)
    cfg = replace(FAST, lambda_act=1.0, act_negatives=2, act_perturbed=1)
    objective = Objective(model, cfg, "none")
    gen = torch.Generator().manual_seed(0)
    out = objective(batch["tokens"], batch["nominal"], batch["realized"], gen)
    assert float(out["act"]) == pytest.approx(np.log(4.0), abs=1e-5)
    assert float(out["act_acc"]) == 0.0
    assert "act" not in Objective(model, replace(FAST, lambda_act=0.0), "none")(
        batch["tokens"], batch["nominal"], batch["realized"])
    opt = torch.optim.Adam(model.predictor.parameters(), lr=3e-3)
    for _ in range(40):
        out = objective(batch["tokens"], batch["nominal"], batch["realized"], gen)
        opt.zero_grad()
        out["act"].backward()
        opt.step()
    out = objective(batch["tokens"], batch["nominal"], batch["realized"], torch.Generator().manual_seed(1))
    assert float(out["act"]) < np.log(4.0) - 0.2
    assert float(out["act_acc"]) > 0.5
    with pytest.raises(ValueError, match="needs negatives"):
        replace(FAST, lambda_act=1.0, act_negatives=0, act_perturbed=0)
