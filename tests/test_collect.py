"""Collected data says what the paper's collection says: realized actions come from the poses,
the gate cuts translation (not yaw) on blocked steps, and it blocks a realistic share."""
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from socialwm.collect import BehaviourPolicy, ShardTask, collect_shard, load_episode, run_episode, summarise
from socialwm.config import load_params
from socialwm.sim.env import SocialNavEnv
from socialwm.sim.robot import body_frame

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def shard(tmp_path_factory):
    params = load_params(ROOT / "params.yaml", "test")
    out = tmp_path_factory.mktemp("collect")
    task = ShardTask(0, "train", (0, 1, 2, 3), n_scenes=2)
    entry = collect_shard(task, params["sim"], params["collect"], str(out))
    return out / entry["file"], entry


def test_realized_action_is_the_pose_change_in_the_body_frame(shard):
    path, entry = shard
    for e in range(entry["episodes"]):
        ep = load_episode(path, e)
        expected = np.array([body_frame(p0, p1) for p0, p1 in zip(ep["robot"][:-1], ep["robot"][1:])])
        np.testing.assert_allclose(ep["realized"], expected, atol=1e-4)


def test_blocked_steps_cut_translation_but_keep_yaw(shard):
    path, entry = shard
    free = []
    for e in range(entry["episodes"]):
        ep = load_episode(path, e)
        ok = ~ep["wall_contact"]
        nominal_xy = np.linalg.norm(ep["nominal"][:, :2], axis=1)
        realized_xy = np.linalg.norm(ep["realized"][:, :2], axis=1)
        b = ep["blocked"] & ok
        assert np.all(realized_xy[b] < nominal_xy[b] - 1e-6)
        np.testing.assert_allclose(ep["realized"][b, 2], ep["nominal"][b, 2], atol=1e-4)
        f = ~ep["blocked"] & ok
        np.testing.assert_allclose(ep["realized"][f], ep["nominal"][f], atol=1e-4)
        free.append(f.sum())
    assert sum(free) > 0


def test_frames_round_trip_through_jpeg(shard):
    path, entry = shard
    ep = load_episode(path, 0)
    assert ep["frames"].dtype == np.uint8 and ep["frames"].shape[-1] == 3
    assert len(ep["frames"]) == len(ep["nominal"]) + 1 == len(ep["robot"])


def test_the_gate_blocks_a_realistic_share_of_transitions():
    """Paper: 18.1% of transitions blocked; the issue asks for 10-25% on the default setting."""
    params = load_params(ROOT / "params.yaml", "default")
    sim_cfg = dataclasses.replace(params["sim"], n_scenes=8,
                                  camera=dataclasses.replace(params["sim"].camera, width=16, height=16))
    cfg = params["collect"]
    env = SocialNavEnv(sim_cfg, mode="collect")
    policy = BehaviourPolicy(sim_cfg.robot, cfg, np.random.default_rng(0))
    blocked = transitions = 0
    for i in range(80):
        ep = run_episode(env, policy, seed=i, scene_index=i % 8, max_steps=cfg.max_steps, jpeg_quality=50)
        blocked += int(ep["blocked"].sum())
        transitions += len(ep["blocked"])
    assert 0.10 <= blocked / transitions <= 0.25, blocked / transitions


def test_in_place_intents_command_no_translation():
    """Wait and turn chunks carry yaw noise only: no few-centimetre command for the gate to cut."""
    params = load_params(ROOT / "params.yaml", "default")
    sim_cfg = dataclasses.replace(params["sim"], n_scenes=2,
                                  camera=dataclasses.replace(params["sim"].camera, width=16, height=16))
    env = SocialNavEnv(sim_cfg, mode="collect")
    policy = BehaviourPolicy(sim_cfg.robot, params["collect"], np.random.default_rng(0))
    _, info = env.reset(seed=0, options={"scene_index": 0})
    seen = {}
    for _ in range(400):
        action = policy.act(info)
        seen.setdefault(policy.mode, []).append(action)
        _, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            _, info = env.reset(seed=1, options={"scene_index": 1})
    for mode in ("wait", "turn"):
        actions = np.asarray(seen[mode])
        assert np.all(actions[:, :2] == 0.0), mode
        assert np.any(actions[:, 2] != 0.0), mode          # the yaw noise stays
    assert np.any(np.abs(np.asarray(seen["proceed"])[:, 1]) > 0.0)   # moving intents keep their translation noise


def test_summary_counts_match_the_shards(shard):
    _, entry = shard
    stats = summarise([entry])
    assert stats["episodes"] == 4 and stats["transitions"] == entry["transitions"]
    assert stats["blocked_fraction"] == pytest.approx(entry["blocked"] / entry["transitions"])
    assert stats["scenes"] == len(entry["scenes"]) <= 2
