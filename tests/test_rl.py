"""The learned baselines (socialwm.rl): seeding, the test-time observation, rewards, actions, the depth row."""
from __future__ import annotations

import dataclasses
import json
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from socialwm.config import load_params
from socialwm.rl import rewards as R
from socialwm.rl.env import (
    ACTIONS,
    DepthSensor,
    ObsBuilder,
    TrainEnv,
    action_table,
    obs_dim,
    pointgoal,
    privileged,
    privileged_batch,
    training_sim_config,
)
from socialwm.rl.ppo import train_row
from socialwm.sim.config import RobotConfig, SimConfig
from socialwm.sim.env import SocialNavCore

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def test_params():
    return load_params(ROOT / "params.yaml", "test")


def _train(params, row, out, **run_changes):
    run = dataclasses.replace(params["train_rl"], **run_changes)
    return train_row(row, params["rl"], params["sim"], run, 2, out, logging.getLogger("test_rl"))


def _weights(path):
    return torch.load(path, weights_only=False)["policy"]


def test_same_seed_same_weights_other_seed_other_weights(test_params, tmp_path):
    a = _train(test_params, "navthinker", tmp_path / "a")
    b = _train(test_params, "navthinker", tmp_path / "b")
    _train(test_params, "navthinker", tmp_path / "c", seed=1)
    assert a["env_steps"] == b["env_steps"] >= test_params["train_rl"].total_steps
    wa, wb, wc = (_weights(tmp_path / d / "model.pt") for d in "abc")
    assert all(torch.equal(wa[k], wb[k]) for k in wa)
    assert not all(torch.equal(wa[k], wc[k]) for k in wa)
    dyn_a = torch.load(tmp_path / "a" / "model.pt", weights_only=False)["dyn"]
    dyn_b = torch.load(tmp_path / "b" / "model.pt", weights_only=False)["dyn"]
    assert all(torch.equal(dyn_a[k], dyn_b[k]) for k in dyn_a)


def test_a_finished_row_is_kept_and_an_interrupted_one_resumes_exactly(test_params, tmp_path, caplog, monkeypatch):
    from socialwm.rl.ppo import Trainer

    whole = _train(test_params, "navthinker", tmp_path / "whole")
    mtime = (tmp_path / "whole" / "model.pt").stat().st_mtime_ns
    assert _train(test_params, "navthinker", tmp_path / "whole") == whole      # up to date: not retrained
    assert (tmp_path / "whole" / "model.pt").stat().st_mtime_ns == mtime
    # killed during update 6 (after the checkpoint of update 4): the rerun resumes and ends where the whole run did
    calls, update = [], Trainer._update

    def dies_at_six(self, *args):
        calls.append(1)
        if len(calls) == 6:
            raise KeyboardInterrupt
        return update(self, *args)

    monkeypatch.setattr(Trainer, "_update", dies_at_six)
    with pytest.raises(KeyboardInterrupt):
        _train(test_params, "navthinker", tmp_path / "cut")
    monkeypatch.setattr(Trainer, "_update", update)
    assert (tmp_path / "cut" / "checkpoint.pt").is_file() and not (tmp_path / "cut" / "model.pt").exists()
    with caplog.at_level(logging.INFO, logger="test_rl"):
        resumed = _train(test_params, "navthinker", tmp_path / "cut")
    assert "resuming at update 4" in caplog.text and not (tmp_path / "cut" / "checkpoint.pt").exists()
    assert resumed["env_steps"] == whole["env_steps"]
    for part in ("policy", "dyn"):
        wa = torch.load(tmp_path / "whole" / "model.pt", weights_only=False)[part]
        wb = torch.load(tmp_path / "cut" / "model.pt", weights_only=False)[part]
        assert all(torch.equal(wa[k], wb[k]) for k in wa), part
    hist = [json.loads((tmp_path / d / "history.json").read_text()) for d in ("whole", "cut")]
    drop = ("steps_per_s", "wall_s")
    assert [{k: v for k, v in r.items() if k not in drop} for r in hist[0]] == \
        [{k: v for k, v in r.items() if k not in drop} for r in hist[1]]


def test_the_test_time_observation_holds_no_human_state(test_params, tmp_path):
    from socialwm.eval.episodes import eval_sim_config, make_episode_set
    from socialwm.eval.runner import episode_context
    from socialwm.rl.eval_policy import RLPolicy
    from socialwm.sim.env import SocialNavEnv

    _train(test_params, "navthinker", tmp_path / "nt")
    sim = test_params["sim"]
    policy = RLPolicy(sim, str(tmp_path / "nt" / "model.pt"), name="navthinker")
    spec = next(e for e in make_episode_set(sim, "home", 8, 0)["episodes"] if e["humans"])
    env = SocialNavEnv(eval_sim_config(sim, "home"), mode="eval", render_obs=False)
    obs, info = env.reset(seed=int(spec["seed"]), options={"episode": spec})
    ctx = episode_context(env, info, spec, "final_position", 1.0)
    # the same depth rows, two worlds: the real pedestrians and pedestrians moved elsewhere (and their count);
    # a policy that reads any human state from info would act differently in the second
    s1, s2 = policy.start(ctx), policy.start(ctx)
    fake = dict(info, humans=np.zeros((9, 2)) + 100.0, min_human_dist=0.0, collision=True)
    camera = {"row": policy.scan(s1, info)}
    policy.scan = lambda state, inf: camera["row"]                 # both worlds' camera rows: the real one
    vec_dim = obs_dim(policy.cfg)
    for _ in range(5):
        a1 = policy.act_batch([s1], [obs], [info])[0]
        a2 = policy.act_batch([s2], [obs], [fake])[0]
        assert np.array_equal(a1, a2)
        assert s1.builder.vector(obs["pose"], obs["goal"]).shape == (vec_dim,)
        assert torch.equal(s1.h, s2.h)
        obs, _, term, trunc, info = env.step(a1)
        camera["row"] = DepthSensor(policy.cfg, sim.camera.hfov_deg, sim.humans.radius_m).scan(
            s1.walls, info["robot_pose"], info["humans"])
        fake = dict(info, humans=-info["humans"])
        if term or trunc:
            break
    # the observation is depth + point goal + previous action, nothing else
    assert vec_dim == policy.cfg.frame_stack * policy.cfg.depth_rays + 3 + 1


def test_the_scan_is_the_depth_images_horizon_row():
    from socialwm.sim.config import CameraConfig
    from socialwm.sim.env import SocialNavEnv
    from socialwm.sim.render import depth_scan, ray_offsets

    cfg = SimConfig(camera=CameraConfig(width=48, height=48), n_scenes=4)
    env = SocialNavEnv(cfg, mode="eval")
    _, info = env.reset(seed=5, options={"scene_index": 1})
    xc = ray_offsets(48, cfg.camera.hfov_deg)
    for _ in range(20):
        _, _, term, trunc, info = env.step([0.2, 0.0, 0.15])
        row = env.render_depth()[24]
        scan = depth_scan(env.scene.walls, info["robot_pose"], info["humans"], xc, cfg.camera.max_depth_m)
        np.testing.assert_allclose(scan, row, atol=1e-4)
        if term or trunc:
            break


def _dense_scan(walls, pose, humans, xc, max_m, radius):
    """Every ray against every wall and pedestrian, no culling: the reference for depth_scan's spans."""
    c, s = math.cos(float(pose[2])), math.sin(float(pose[2]))
    dx, dy = c + s * xc, s - c * xc
    best = np.full(len(xc), float(max_m))
    for (ax, ay), (bx, by) in np.asarray(walls, np.float64).reshape(-1, 2, 2) - np.asarray(pose[:2]):
        ex, ey = bx - ax, by - ay
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / (dx * ey - dy * ex)
            t = (ax * ey - ay * ex) * inv
            u = (dy * ax - dx * ay) * inv
        best = np.minimum(best, np.where((t > 1e-6) & (u >= 0.0) & (u <= 1.0), t, np.inf))
    for rx, ry in np.asarray(humans, np.float64).reshape(-1, 2) - np.asarray(pose[:2]):
        b = dx * rx + dy * ry
        cc = rx * rx + ry * ry - radius * radius
        disc = b * b - (1.0 + xc * xc) * cc
        th = (b - np.sqrt(np.maximum(disc, 0.0))) / (1.0 + xc * xc)
        best = np.minimum(best, np.where((disc > 0) & (th > 1e-6) & (cc > 0), th, np.inf))
    return best.astype(np.float32)


def test_one_ray_cast_for_all_envs_equals_one_per_env():
    """The lockstep envs' batched ray cast is the per-robot depth_scan bit for bit, and both are every ray
    against every wall and pedestrian (the angular spans drop no hit), including robots with no walls in view,
    no pedestrians, nothing at all in range, or standing on a wall; and TrainEnv's observations are made of it."""
    from socialwm.sim.render import depth_scan, depth_scan_batch, ray_offsets
    from socialwm.sim.scene import make_scene

    xc = ray_offsets(32, 90.0)
    rng = np.random.default_rng(0)
    scenes = [make_scene("home", "train", i).walls for i in range(3)] + [make_scene("transfer", "train", 0).walls]
    walls, poses, humans = [], [], []
    for k in range(24):
        w = scenes[k % 4] if k % 5 else np.zeros((0, 2, 2))
        pts = np.asarray(w).reshape(-1, 2)
        x, y = rng.uniform(pts.min(0), pts.max(0)) if len(pts) else rng.uniform(0, 5, 2)
        walls.append(w)
        poses.append(np.array([x, y, rng.uniform(-np.pi, np.pi)]))
        humans.append(rng.uniform(-3, 3, (int(rng.integers(0, 4)), 2)) + (x, y) if k % 3 else np.zeros((0, 2)))
    poses[0] = np.array([1e3, 1e3, 0.0])                                     # everything behind or out of range
    # robots on a wall's end point and middle, facing along it, across it and diagonally
    w = np.asarray(scenes[1])
    for j in range(0, len(w), 7):
        ang = math.atan2(w[j, 1, 1] - w[j, 0, 1], w[j, 1, 0] - w[j, 0, 0])
        for pt, th in ((w[j, 0], ang), (0.5 * (w[j, 0] + w[j, 1]), ang + np.pi / 2), (w[j, 1], ang + np.pi / 4)):
            walls.append(w)
            poses.append(np.array([pt[0], pt[1], th]))
            humans.append(np.zeros((0, 2)))
    batch = depth_scan_batch(walls, poses, humans, xc, 10.0, 0.3)
    single = np.stack([depth_scan(w, p, h, xc, 10.0, 0.3) for w, p, h in zip(walls, poses, humans)])
    assert np.array_equal(batch, single)
    assert np.array_equal(single, np.stack([_dense_scan(w, p, h, xc, 10.0, 0.3)
                                            for w, p, h in zip(walls, poses, humans)]))
    assert (single < 10.0).any() and (single == 10.0).all(1).any()         # hits, and a robot that sees nothing
    sim = SimConfig(n_scenes=4)
    env = TrainEnv(sim, load_params(ROOT / "params.yaml", "test")["rl"], 3, 2, seed=0)
    for _ in range(4):
        env.step(np.array([1, 2, 1]), R.habitat)
        for i, core in enumerate(env.cores):
            assert np.array_equal(env.last_scan[i], env.sensor.scan(core.scene.walls, core.physics.pose,
                                                                    core.humans))


def test_actions_map_into_the_bounds():
    for robot in (RobotConfig(), RobotConfig(fwd_max_m=0.1, yaw_max_rad=0.2, fwd_min_m=0.0, lat_max_m=0.0)):
        table = action_table(robot)
        assert table.shape == (len(ACTIONS), 3)
        assert (table >= np.array(robot.action_low) - 1e-12).all()
        assert (table <= np.array(robot.action_high) + 1e-12).all()
        np.testing.assert_allclose(table[ACTIONS.index("stop")], 0.0)
        assert table[ACTIONS.index("forward")][0] == robot.fwd_max_m
        assert table[ACTIONS.index("turn_left")][2] == robot.yaw_max_rad > 0
        assert table[ACTIONS.index("turn_right")][2] == -robot.yaw_max_rad


def _ev(**kw):
    base = dict(geo_prev=5.0, geo_new=4.75, success=False, collision=False, wall_contact=False, goal_dist=4.0)
    return R.StepEvent(**{**base, **kw})


def test_habitat_reward():
    assert R.habitat(_ev()) == pytest.approx(0.25 - 0.01)
    assert R.habitat(_ev(geo_new=5.25)) == pytest.approx(-0.25 - 0.01)
    assert R.habitat(_ev(success=True, geo_new=0.1)) == pytest.approx(4.9 - 0.01 + 2.5)
    assert R.habitat(_ev(geo_new=float("inf"))) == pytest.approx(-0.01)


def test_falcon_reward():
    assert R.falcon(_ev()) == pytest.approx(-0.002 + 1.5 * 0.25)
    assert R.falcon(_ev(success=True, geo_new=0.1, goal_dist=0.1)) == pytest.approx(-0.002 + 1.5 * 4.9 + 10)
    # humans within 2 m cost -0.003 exp(-d / 2) each while the goal is more than 2 m away; one at 3 m costs nothing
    near = _ev(human_dists=np.array([1.0, 0.6, 3.0]), path_hit=np.array([-1, -1, -1]))
    assert R.falcon(near) == pytest.approx(-0.002 + 0.375 - 0.003 * (np.exp(-0.5) + np.exp(-0.3)))
    assert R.falcon(dataclasses.replace(near, goal_dist=1.5)) == pytest.approx(-0.002 + 0.375)
    # the first of a human's next path points on the robot, at index t: -0.0005 / (1 + t)
    path = _ev(human_dists=np.array([5.0, 5.0]), path_hit=np.array([0, 2]))
    assert R.falcon(path) == pytest.approx(-0.002 + 0.375 - 0.0005 * (1 + 1 / 3))
    assert R.falcon(_ev(collision=True)) == pytest.approx(-0.002 + 0.375 - 0.015)
    assert R.falcon(_ev(wall_contact=True, geo_new=5.0)) == pytest.approx(-0.002 - 0.005)
    assert R.REWARDS["navthinker"] is R.falcon and R.REWARDS["ppo_pointnav"] is R.habitat


def test_observation_and_privileged_targets(test_params):
    cfg, sim = test_params["rl"], test_params["sim"]
    b = ObsBuilder(cfg)
    scan = np.linspace(0, 1, cfg.depth_rays, dtype=np.float32)
    b.reset(scan)
    v = b.vector([0.0, 0.0, 0.0], [0.0, 3.0])
    assert v.shape == (obs_dim(cfg),) and v[-1] == 0                    # no previous action yet
    np.testing.assert_allclose(v[-4:-1], [3.0 / cfg.depth_max_m, 0.0, 1.0], atol=1e-6)   # goal to the left
    b.push(scan[::-1], 2)
    assert b.vector([0, 0, 0], [1, 0])[-1] == 3
    np.testing.assert_allclose(pointgoal([1.0, 1.0, np.pi / 2], [1.0, 3.0], 10.0), [0.2, 1.0, 0.0], atol=1e-6)
    sensor = DepthSensor(cfg, sim.camera.hfov_deg, sim.humans.radius_m)
    assert sensor.scan(np.zeros((0, 2, 2)), [0, 0, 0], np.array([[2.0, 0.0]]))[cfg.depth_rays // 2] == \
        pytest.approx((2.0 - 0.3) / cfg.depth_max_m, abs=0.02)
    env = TrainEnv(sim, cfg, 2, 2, seed=0, need_privileged=True)
    for _ in range(5):
        env.step(np.array([1, 2]), R.falcon)
    for i, p in enumerate(env.priv):
        core = env.cores[i]
        n = len(core.humans)
        assert p["count"] == min(n, cfg.aux_humans) and p["mask"].sum() == min(n, cfg.aux_humans)
        if n:
            x, y, yaw = core.physics.pose
            d = np.hypot(*(core.humans - (x, y)).T)
            assert np.hypot(*p["pos"][0]) == pytest.approx(d.min(), abs=1e-4)   # nearest first, robot frame


def _walk(start, route, step_m, n_points):
    """Reference: n_points points step_m apart walked along [start, *route], the end point once it is reached."""
    pts, (px, py), left, k = [], start, step_m, 0
    while len(pts) < n_points:
        if k >= len(route):
            pts.append((px, py))
            continue
        tx, ty = route[k]
        seg = math.hypot(tx - px, ty - py)
        if seg >= left:
            px, py = px + (tx - px) * left / seg, py + (ty - py) * left / seg
            pts.append((px, py))
            left = step_m
        else:
            left, (px, py), k = left - seg, (tx, ty), k + 1
    return np.array(pts)


def test_privileged_targets_walk_each_route_and_find_the_robot_on_a_path():
    """Hand-made humans: one walking straight through the robot (its 4th point is on it: path_hit 3), one turning
    a corner, one at the end of its route (all its points where it stands), one far behind; the batched targets
    are those of a walk along each route, nearest first in the robot's frame, and one core's are the batch's row."""
    crowd = type("Crowd", (), {})()
    crowd.step_s = 0.25
    crowd.routes = [np.array([[-1.0, 0.0]]), np.array([[2.0, 1.0], [2.0, 3.0]]), np.zeros((0, 2)),
                    np.array([[9.0, 9.0], [-9.0, 9.0]])]
    crowd.wp_index = [0, 0, 0, 1]
    crowd._speed = [1.0, 2.0, 1.0, 1.0]                                  # m/s: 0.25 / 0.5 / 0.25 / 0.25 m a step
    humans = np.array([[1.0, 0.0], [1.5, 1.0], [0.0, 2.0], [-5.0, 9.0]])
    pose = [0.0, 0.0, math.pi / 2]                                       # facing +y: robot frame (y, -x)
    empty = type("Crowd", (), {"step_s": 0.25, "routes": [], "wp_index": [], "_speed": []})()
    p = privileged_batch([(pose, humans, crowd), (pose, np.zeros((0, 2)), empty)], 3, 4)
    assert p[0]["path_hit"].tolist() == [3, -1, -1, -1]
    np.testing.assert_allclose(p[0]["dists"], np.hypot(*humans.T))
    assert p[0]["count"] == 3 and p[0]["mask"].tolist() == [1, 1, 1]
    order = np.argsort(np.hypot(*humans.T), kind="stable")[:3]         # 0 (1 m), 1 (1.8 m), 2 (2 m)
    for slot, h in enumerate(order):
        walk = _walk(humans[h], crowd.routes[h][crowd.wp_index[h]:], crowd._speed[h] * 0.25, 4)
        np.testing.assert_allclose(p[0]["future"][slot], np.stack([walk[:, 1], -walk[:, 0]], 1), atol=1e-6)
        np.testing.assert_allclose(p[0]["pos"][slot], [humans[h, 1], -humans[h, 0]], atol=1e-6)
    np.testing.assert_allclose(p[0]["future"][1][:, 0], [1.0, 1.5, 2.0, 2.5], atol=1e-6)   # round the corner
    np.testing.assert_allclose(p[0]["future"][2], [[2.0, 0.0]] * 4, atol=1e-6)             # route ended
    assert p[1]["count"] == 0 and not p[1]["mask"].any() and len(p[1]["dists"]) == 0


def test_lockstep_envs_equal_each_env_stepped_alone(test_params):
    """TrainEnv (every env steps, then one privileged pass and one ray cast; ended episodes' rewards and final
    observations from their last state, kept through the next episode's start) equals each env stepped on its
    own, bit for bit: observations, rewards, ends, final observations, episode stats, privileged targets."""
    cfg = test_params["rl"]
    sim = test_params["sim"]
    sim = dataclasses.replace(sim, episode=dataclasses.replace(sim.episode, max_steps=6))   # truncations too
    env = TrainEnv(sim, cfg, 3, 2, seed=4, need_privileged=True)
    ref_sim = training_sim_config(sim, 2)
    cores = [SocialNavCore(ref_sim, mode="eval") for _ in range(3)]
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(4).spawn(3)]
    builders = [ObsBuilder(cfg) for _ in range(3)]
    table, sensor = action_table(ref_sim.robot), env.sensor
    ret, length = np.zeros(3), np.zeros(3, int)

    def start(i):
        cores[i].reset(rngs[i], scene_index=int(rngs[i].integers(2)))
        builders[i].reset(sensor.scan(cores[i].scene.walls, cores[i].physics.pose, cores[i].humans))
        ret[i], length[i] = 0.0, 0
        return builders[i].vector(cores[i].physics.pose, cores[i].goal), privileged(cores[i], cfg.aux_humans,
                                                                                   cfg.aux_future_points)

    first = [start(i) for i in range(3)]
    assert np.array_equal(env.obs, np.stack([o for o, _ in first]))
    rng, ended = np.random.default_rng(0), 0
    for _ in range(30):
        actions = rng.integers(0, 4, 3)
        obs, rew, done, trunc, final, stats = env.step(actions, R.falcon)
        want_final, want_stats = {}, []
        for i, a in enumerate(actions.tolist()):
            core = cores[i]
            geo0 = core.geodesic
            info, _, term, tr = core.step(table[a])
            pv = privileged(core, cfg.aux_humans, cfg.aux_future_points)
            r = R.falcon(R.StepEvent(geo0, core.geodesic, bool(info["success"]), bool(info["collision"]),
                                     bool(info["wall_contact"]), math.hypot(*(info["robot_pose"][:2] - core.goal)),
                                     pv["dists"], pv["path_hit"]))
            assert rew[i] == np.float32(r)
            ret[i] += r
            length[i] += 1
            builders[i].push(sensor.scan(core.scene.walls, core.physics.pose, core.humans), a)
            o = builders[i].vector(core.physics.pose, core.goal)
            assert done[i] == (term or tr) and trunc[i] == (tr and not term)
            if term or tr:
                if tr and not term:
                    want_final[i] = o
                want_stats.append({"return": float(ret[i]), "length": int(length[i]),
                                   "success": bool(info["success"]), "collision": bool(info["collision"]) and term,
                                   "timeout": bool(tr and not term)})
                o, pv = start(i)
                ended += 1
            assert np.array_equal(obs[i], o)
            for key, value in pv.items():
                assert np.array_equal(env.priv[i][key], value), key
        assert final.keys() == want_final.keys() and all(np.array_equal(final[i], want_final[i]) for i in final)
        assert stats == want_stats
    assert ended >= 6


def test_paired_difference_of_collisions(tmp_path):
    import pandas as pd

    from socialwm.report.rl import _verdict, paired_difference

    ids = [f"e{i}" for i in range(40)]
    for name, coll in (("a", [0] * 40), ("b", [1] * 20 + [0] * 20), ("c", [0] * 39 + [1])):
        (tmp_path / name).mkdir()
        pd.DataFrame({"episode_id": ids, "collision": coll}).to_csv(tmp_path / name / "episodes.csv", index=False)
    ab = paired_difference(tmp_path / "a", tmp_path / "b")
    assert ab["diff"] == pytest.approx(-0.5) and ab["ci95"][1] < 0 and ab["episodes"] == 40
    assert _verdict(ab, "below", "above") == "below"
    assert _verdict(paired_difference(tmp_path / "b", tmp_path / "a"), "below", "above") == "above"
    assert _verdict(paired_difference(tmp_path / "a", tmp_path / "c"), "below", "above").startswith("not")
    assert paired_difference(tmp_path / "a", tmp_path / "missing") is None
