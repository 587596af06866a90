"""Latent-representation ablation: the probes measure what the paper's table says, and
the end-to-end LeWM encoder trains under SIGReg and resumes.

- the pose probe recovers a linear map (R^2 ~ 1) and finds nothing in noise (R^2 ~ 0);
- the relative-motion target is the motion in the first frame's body frame, yaw wrapped;
- Err@Min / Regret: a cost that ranks like the distance has zero regret, an adversarial one the
  worst candidate's;
- a tiny LeWM lowers its loss on frames whose content follows the action, and a run interrupted
  after an epoch resumes to the same result;
- the whole ablation runs on the test-profile artifacts (when they exist).
"""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from socialwm.encoders.config import EncoderConfig
from socialwm.latent.ablation import run_latent_ablation
from socialwm.latent.config import LatentAblationConfig
from socialwm.latent.lewm import LeWM, load_lewm, train_lewm
from socialwm.latent.probe import (
    _Ridge,
    cosine_cost,
    err_at_min_spread,
    fit_ridge_cv,
    goal_ranking,
    r2_score,
    relative_motion,
    wrap_angle,
)

ROOT = Path(__file__).resolve().parent.parent

TINY = dict(image_size=16, patch_size=4, dim=16, depth=1, heads=2, latent_dim=8, projector_hidden=16, tokens=4,
            predictor_depth=1, predictor_heads=2, history_len=2, batch_size=16, lr=3e-3, sigreg_projections=16,
            val_windows=32, num_threads=1, progress=False, device="cpu")


@pytest.fixture(autouse=True)
def _one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


# ------------------------------------------------------------------------------------------
# pose probe
# ------------------------------------------------------------------------------------------
def _split(rng, n, f, noise):
    x = rng.normal(size=(n, f)) * rng.uniform(0.1, 10, f)        # unequal feature scales: standardisation matters
    w = rng.normal(size=(f, 3))
    y = (x / x.std(0)) @ w + noise * rng.normal(size=(n, 3))
    return x, y


def test_ridge_probe_recovers_a_linear_map_and_finds_nothing_in_noise():
    rng = np.random.default_rng(0)
    x, y = _split(rng, 600, 20, 0.01)
    groups = np.repeat(np.arange(6), 100)
    probe = fit_ridge_cv(x[:400], y[:400], groups[:400], (1e-3, 1e-1, 10.0, 1e3, 1e5), folds=4, seed=0)
    assert r2_score(y[400:], probe.predict(x[400:])).min() > 0.99
    assert probe.alphas.max() <= 10.0                             # CV picks a light penalty for a clean map
    noise = rng.normal(size=(600, 3))
    probe = fit_ridge_cv(x[:400], noise[:400], groups[:400], (1e-3, 1e-1, 10.0, 1e3, 1e5), folds=4, seed=0)
    r2 = r2_score(noise[400:], probe.predict(x[400:]))
    assert np.all(np.abs(r2) < 0.05), r2
    assert probe.alphas.min() >= 1e3                              # and shrinks to the mean on noise


def test_primal_dual_and_rbf_ridge_agree_where_they_must():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(50, 8)).astype(np.float32)
    y = rng.normal(size=(50, 2))
    xt = rng.normal(size=(7, 8)).astype(np.float32)
    primal = _Ridge(y, x=x).predict([0.5], xt)
    dual = _Ridge(y, gram=x @ x.T).predict([0.5], xt @ x.T)
    np.testing.assert_allclose(primal, dual, rtol=1e-4, atol=1e-5)
    # a nonlinear target the linear probe cannot read: the product of two features
    x, groups = rng.normal(size=(800, 2)), np.arange(800) % 8
    y = np.stack([x[:, 0] * x[:, 1]] * 3, axis=1)
    lin = fit_ridge_cv(x[:600], y[:600], groups[:600], (1e-3, 1e-1, 10.0), 4, 0, kernel="linear")
    rbf = fit_ridge_cv(x[:600], y[:600], groups[:600], (1e-3, 1e-1, 10.0), 4, 0, kernel="rbf")
    assert r2_score(y[600:], lin.predict(x[600:])).max() < 0.1
    assert r2_score(y[600:], rbf.predict(x[600:])).min() > 0.8


def test_relative_motion_is_expressed_in_the_first_frame_and_wraps_yaw():
    pose_i = np.array([[1.0, 2.0, np.pi / 2], [0.0, 0.0, 0.0], [5.0, 5.0, 3.0]])
    pose_j = np.array([[1.0, 3.0, np.pi / 2 + 0.3], [0.0, 1.0, -0.2], [5.0, 5.0, -3.0]])
    m = relative_motion(pose_i, pose_j)
    np.testing.assert_allclose(m[0], [1.0, 0.0, 0.3], atol=1e-12)      # facing +y, moved +y: 1 m forward
    np.testing.assert_allclose(m[1], [0.0, 1.0, -0.2], atol=1e-12)     # facing +x, moved +y: 1 m to the left
    np.testing.assert_allclose(m[2], [0.0, 0.0, 2 * np.pi - 6.0], atol=1e-12)  # 3 -> -3 rad is +0.28, not -6
    assert wrap_angle(np.pi) == pytest.approx(np.pi) and wrap_angle(-np.pi) == pytest.approx(np.pi)


# ------------------------------------------------------------------------------------------
# goal ranking
# ------------------------------------------------------------------------------------------
def test_err_at_min_and_regret_on_a_hand_made_case():
    dist = np.array([[0.5, 0.2, 1.0, 2.0], [0.3, 0.9, 0.1, 0.4]])
    perfect = goal_ranking(dist, dist)                               # cost ranks like the distance
    np.testing.assert_allclose(perfect["err_at_min_m"], [0.2, 0.1])
    np.testing.assert_allclose(perfect["regret_m"], [0.0, 0.0])
    adversarial = goal_ranking(-dist, dist)                          # picks the farthest candidate
    np.testing.assert_allclose(adversarial["err_at_min_m"], [2.0, 0.9])
    np.testing.assert_allclose(adversarial["regret_m"], [1.8, 0.8])
    valid = np.array([[True, True, True, False], [True, True, True, True]])
    masked = goal_ranking(-dist, dist, valid)                        # padded candidates never win
    np.testing.assert_allclose(masked["err_at_min_m"], [1.0, 0.9])
    # the latent cost: the candidate whose latent points like the goal's is selected
    goal = np.array([[1.0, 0.0, 0.0]])
    cand = np.array([[[0.0, 1.0, 0.0], [3.0, 0.1, 0.0], [-1.0, 0.0, 0.0]]])
    cost = cosine_cost(goal, cand)
    assert np.argmin(cost[0]) == 1 and cost[0, 2] == pytest.approx(1.0)


def test_err_at_min_spread_splits_the_mean_into_near_and_far_picks():
    err = np.array([0.0, 0.1, 0.2, 0.3, 1.5, 3.0, 0.4, 0.5])            # two look-alike picks far away
    s = err_at_min_spread(err)
    assert s["err_at_min_median_m"] == pytest.approx(0.35)
    assert s["far_pick_share"] == pytest.approx(0.25)
    assert s["far_pick_mean_m"] == pytest.approx(4.5 / 8)                  # their part of the mean (0.75 m)
    assert err.mean() - s["far_pick_mean_m"] == pytest.approx(1.5 / 8)     # what the near picks add
    assert err_at_min_spread(err, far_m=5.0)["far_pick_share"] == 0.0


# ------------------------------------------------------------------------------------------
# LeWM
# ------------------------------------------------------------------------------------------
class ShiftWindows:
    """Synthetic frames of a wrapped random texture; the action's yaw shifts the view sideways,
    its forward component brightens it: what the predictor must learn from the action."""

    def __init__(self, n, size, window, seed):
        rng = np.random.default_rng(seed)
        base = rng.integers(0, 256, (n, size, 4 * size, 3)).astype(np.float32)
        base = (base + np.roll(base, 1, 2) + np.roll(base, 1, 1)) / 3                # a little smoother
        self.actions = np.stack([rng.uniform(-0.1, 0.25, (n, window - 1)), np.zeros((n, window - 1)),
                                 rng.choice([-0.35, 0.0, 0.35], (n, window - 1))], -1).astype(np.float32)
        frames = np.empty((n, window, size, size, 3), np.uint8)
        for i in range(n):
            shift, light = 0, 0.0
            for t in range(window):
                frames[i, t] = np.clip(np.roll(base[i], shift, axis=1)[:, :size] * (0.6 + light), 0, 255)
                if t < window - 1:
                    shift += int(round(self.actions[i, t, 2] / 0.35 * 2))
                    light += self.actions[i, t, 0]
        self.frames = frames

    def __len__(self):
        return len(self.frames)

    def batch(self, rows, device="cpu"):
        return torch.from_numpy(self.frames[rows]).to(device), torch.from_numpy(self.actions[rows]).to(device)


def test_sigreg_trained_lewm_lowers_its_loss_and_resumes(tmp_path):
    cfg = LatentAblationConfig(**TINY, epochs=6, windows_per_epoch=64)
    train, val = ShiftWindows(128, 16, 3, 0), ShiftWindows(32, 16, 3, 1)
    full = train_lewm("patch", train, val, cfg, tmp_path / "full")
    losses = [h["train"]["loss"] for h in full["history"]]
    assert losses[-1] < 0.8 * losses[0], losses
    assert full["history"][-1]["train"]["emb_std"] > 0.2              # SIGReg: the embedding did not collapse
    # interrupted after one epoch, then rerun: resumes and ends where the uninterrupted run did
    part = train_lewm("patch", train, val, cfg, tmp_path / "resumed", stop_after_epoch=1)
    assert len(part["history"]) == 1 and not part["complete"] and not (tmp_path / "resumed" / "model.pt").exists()
    resumed = train_lewm("patch", train, val, cfg, tmp_path / "resumed")
    assert [h["epoch"] for h in resumed["history"]] == [1, 2, 3, 4, 5, 6]
    np.testing.assert_allclose([h["train"]["loss"] for h in resumed["history"]], losses, rtol=1e-4)
    model = load_lewm(tmp_path / "resumed" / "model.pt")
    frames = val.frames[:5, 0]
    np.testing.assert_allclose(model.features(frames), resumed["model"].features(frames), rtol=1e-5, atol=1e-6)
    assert model.features(frames).shape == (5, cfg.tokens * cfg.latent_dim)


def test_lewm_readouts_have_the_documented_shapes():
    cfg = LatentAblationConfig(**TINY)
    frames = np.zeros((3, 20, 20, 3), np.uint8)                      # any input size: resized to image_size
    assert LeWM(cfg, "cls").features(frames).shape == (3, cfg.latent_dim)
    assert LeWM(cfg, "patch").features(frames).shape == (3, cfg.tokens * cfg.latent_dim)
    with pytest.raises(ValueError, match="tokens"):
        LatentAblationConfig(**{**TINY, "tokens": 9})                 # 3x3 does not divide the 4x4 patch grid


# ------------------------------------------------------------------------------------------
# end to end on the test profile
# ------------------------------------------------------------------------------------------
def test_run_latent_ablation_end_to_end_on_the_test_profile(chain, tmp_path):
    art = chain[0] / "artifacts" / "test"                   # the session's test-profile chain (conftest.py)
    cfg = LatentAblationConfig(**{**TINY, "image_size": 32, "patch_size": 8}, epochs=1, windows_per_epoch=32,
                               probe_train_pairs=80, probe_val_pairs=40, goals=10, goal_candidates=6,
                               cv_folds=2, bootstrap=50, encode_batch_size=32)
    from test_encoders import official_dinov2_vits14_state_dict  # random weights, the release's layout

    ckpt = tmp_path / "dinov2_vits14_pretrain.pth"
    torch.save(official_dinov2_vits14_state_dict(), ckpt)
    enc_cfg = EncoderConfig(tokens=4, image_size=64, dinov2_checkpoint=str(ckpt), device="cpu")
    cfg = replace(cfg, dinov2_image_size=28)
    rows = run_latent_ablation(art / "collect", art / "encode_cache", tmp_path / "out", cfg, enc_cfg)
    assert list(rows) == ["LeWM-CLS", "LeWM-Patch", "DINOv2-CLS", "DINOv2-Patch", "EfficientNet-Lite0-Global",
                          "EfficientNet-Lite0-Patch"]
    for name, r in rows.items():
        for key in ("R2_x", "R2_y", "R2_yaw", "err_at_min_m", "regret_m"):
            assert np.isfinite(r[key]), (name, key)
            lo, hi = r["ci95"][key]
            assert lo <= hi
        assert r["regret_m"] >= 0 and r["err_at_min_m"] >= r["oracle_m"]
        assert r["n_pairs"] == 40 and r["n_goals"] == 10
    assert len({r["oracle_m"] for r in rows.values()}) == 1          # the same goals for every row
    assert rows["DINOv2-Patch"]["feature_dim"] == 4 * 384 and rows["LeWM-CLS"]["feature_dim"] == cfg.latent_dim
    assert (tmp_path / "out" / "lewm_cls" / "model.pt").is_file() and (tmp_path / "out" / "meta.json").is_file()
