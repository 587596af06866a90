"""Social-WM+'s goal localiser (socialwm.localiser): the depth CNN's plumbing, the walls matcher on true depth
rows, the node-by-node placement of a route's views, and the policy planning toward the placed goal."""
import dataclasses

import numpy as np
import pytest
import torch
from test_planner import FakeEncoder, FixedProposer, LineWorld

from socialwm.eval.policy import EpisodeContext
from socialwm.eval.topomap import TopologicalMemory
from socialwm.localiser.config import LocaliserConfig
from socialwm.localiser.goal import GoalLocaliser
from socialwm.localiser.matcher import WallMatcher
from socialwm.localiser.model import DepthFromRGB, load_depth_model
from socialwm.planner.social_wm import SocialWMPolicy
from socialwm.sim import geodesic as G
from socialwm.sim.config import SimConfig
from socialwm.sim.env import SocialNavEnv
from socialwm.sim.render import depth_scan, ray_offsets

CFG = LocaliserConfig()


def true_depth(walls, poses, cfg=CFG):
    xc = ray_offsets(cfg.rays, 90.0)
    return np.stack([depth_scan(walls, p, np.zeros((0, 2)), xc, cfg.max_depth_m) for p in poses])


def episode(seed=0):
    env = SocialNavEnv(SimConfig(split="test", n_scenes=4), mode="eval", render_obs=False)
    _, info = env.reset(seed=seed)
    scene = env.unwrapped.scene
    return scene, G.get_grid(scene, 0.25, 0.1), info


class TrueDepth:
    """A stand-in for the depth CNN that returns given depth rows in order (the images are ignored)."""

    cfg = CFG

    def __init__(self, rows):
        self.rows = list(rows)

    def predict(self, images):
        out, self.rows = np.stack(self.rows[:len(images)]), self.rows[len(images):]
        return out


def test_the_cnn_maps_a_view_to_one_depth_per_ray_and_its_checkpoint_round_trips(tmp_path):
    cfg = LocaliserConfig(channels=(4, 8), rays=16, input_height=32)
    torch.manual_seed(0)
    model = DepthFromRGB(cfg, scale=1.5)
    images = np.random.default_rng(0).integers(0, 255, (3, 48, 48, 3), dtype=np.uint8)
    depth = model.predict(images)
    assert depth.shape == (3, 16) and np.all(depth > 0) and np.all(depth <= cfg.max_depth_m)
    model.save(tmp_path / "m.pt")
    again = load_depth_model(tmp_path / "m.pt")
    assert float(again.scale) == 1.5 and again.cfg == cfg
    np.testing.assert_allclose(again.predict(images), depth)
    with pytest.raises(ValueError, match="divisible"):
        LocaliserConfig(channels=(4, 8, 8), input_height=36)


def test_a_view_is_placed_where_it_was_taken_from_its_true_depth_and_not_elsewhere():
    scene, grid, info = episode()
    matcher = WallMatcher(scene.walls, grid, CFG, 90.0)
    pose = np.asarray(info["robot_pose"], np.float64)
    depth = true_depth(scene.walls, [pose])[0]
    found, score = matcher.localise_goal(depth)
    assert np.hypot(*(found[:2] - pose[:2])) < 0.15
    assert abs((found[2] - pose[2] + np.pi) % (2 * np.pi) - np.pi) < np.radians(6)
    far = pose + np.array([0.0, 0.0, np.pi])                      # the same spot facing the other way scores worse
    assert matcher.score(far[None], depth)[0] > score + 0.01


def test_route_nodes_are_placed_one_after_the_other_from_the_start():
    scene, grid, info = episode()
    memory = TopologicalMemory.from_route(np.asarray(info["route"]), 1.0)
    assert len(memory) >= 4
    matcher = WallMatcher(scene.walls, grid, CFG, 90.0)
    poses, scores = matcher.localise_route(true_depth(scene.walls, memory.node_poses), info["robot_pose"][:2], 1.0)
    err = np.hypot(*(poses[:, :2] - memory.node_poses[:, :2]).T)
    assert err[0] == pytest.approx(np.hypot(*(info["robot_pose"][:2] - memory.node_poses[0, :2])), abs=1e-9)
    assert np.median(err) < 0.1 and err[-1] < 0.2, err
    # garbage depth rows (every ray 1 m) place the nodes nowhere near the route
    poses, _ = matcher.localise_route(np.ones((len(memory), CFG.rays)), info["robot_pose"][:2], 1.0)
    assert np.hypot(*(poses[-1, :2] - memory.node_poses[-1, :2])) > 0.3


def test_social_wm_plus_plans_toward_the_placed_goal_image_never_the_true_goal():
    scene, grid, info = episode()
    memory = TopologicalMemory.from_route(np.asarray(info["route"]), 1.0)
    spec = {"family": "home", "split": "test", "scene_index": int(scene.index),
            "start": [float(v) for v in info["robot_pose"]]}
    images = {"final": np.zeros((8, 8, 3), np.uint8), "nodes": np.zeros((len(memory), 8, 8, 3), np.uint8)}
    fake_goal = np.asarray(info["goal"]) + [5.0, 5.0]            # what the policy must never plan toward
    ctx = EpisodeContext(spec=spec, goal_setting="image_subgoal", goal_xy=fake_goal, route=np.zeros((2, 2)),
                         memory=memory, goal_images=images, nav_grid=grid, goal_field=None)
    depths = true_depth(scene.walls, memory.node_poses)

    class World(LineWorld):
        class cfg(LineWorld.cfg):
            horizon_len = 4

    chunks = np.stack([np.tile([0.25, 0.0, 0.0], (4, 1)), np.tile([0.0, 0.0, 0.35], (4, 1))])
    policy = SocialWMPolicy(World(), FakeEncoder(), FixedProposer(chunks), 2, tau=None, jpeg_quality=None,
                            position_distance="geodesic",
                            localiser=GoalLocaliser(TrueDepth(depths), 90.0, 1.0))
    state = policy.start(ctx)
    assert state.target == "position" and not state.subgoals and state.ctx.memory is None
    assert np.hypot(*(state.ctx.goal_xy - memory.goal_xy)) < 0.2
    assert state.ctx.goal_field.distance(state.ctx.goal_xy) < 0.15
    log = policy.episode_log(state)
    assert log["localised_views"].shape == (len(memory), 3) and log["localised_goal"].shape == (2,)
    # with the recovery, its route candidates follow the placed goal's route, never the reference route
    from socialwm.planner.config import RecoveryConfig
    from socialwm.sim.config import RobotConfig

    rec = SocialWMPolicy(World(), FakeEncoder(), FixedProposer(chunks), 2, tau=None, jpeg_quality=None,
                         position_distance="geodesic", recovery_cfg=RecoveryConfig(), robot_cfg=RobotConfig(),
                         localiser=GoalLocaliser(TrueDepth(depths), 90.0, 1.0))
    state = rec.start(dataclasses.replace(ctx, route=np.stack([fake_goal, fake_goal + 1.0])))
    route = state.recovery.base_route
    assert np.hypot(*(route[-1] - state.ctx.goal_xy)) < 1e-9 and np.hypot(*(route[0] - spec["start"][:2])) < 1e-9
    # the paper-faithful row (no localiser) keeps eq. 10's image cost on the memory's node images
    plain = SocialWMPolicy(World(), FakeEncoder(), FixedProposer(chunks), 2, tau=None, jpeg_quality=None)
    state = plain.start(dataclasses.replace(ctx, goal_xy=np.asarray(info["goal"])))
    assert state.target == "image" and state.subgoals and "localised_goal" not in plain.episode_log(state)


def test_arrived_at_a_goal_place_without_success_the_robot_heads_for_the_next():
    scene, grid, info = episode()
    memory = TopologicalMemory.from_route(np.asarray(info["route"]), 1.0)
    start = np.asarray(info["robot_pose"], np.float64)
    spec = {"family": "home", "split": "test", "scene_index": int(scene.index), "start": start.tolist()}
    ctx = EpisodeContext(spec=spec, goal_setting="final_image", goal_xy=np.zeros(2), route=np.zeros((2, 2)),
                         goal_images={"final": np.zeros((8, 8, 3), np.uint8)}, nav_grid=grid)

    class World(LineWorld):
        class cfg(LineWorld.cfg):
            horizon_len = 4

    chunks = np.stack([np.tile([0.25, 0.0, 0.0], (4, 1))])
    cfg = dataclasses.replace(CFG, hypotheses=2)
    policy = SocialWMPolicy(World(), FakeEncoder(), FixedProposer(chunks), 1, tau=None, jpeg_quality=None,
                            position_distance="geodesic",
                            localiser=GoalLocaliser(TrueDepth(true_depth(scene.walls, memory.node_poses[-1:])), 90.0,
                                                    1.0, cfg))
    state = policy.start(ctx)
    goals = state.goals
    assert len(goals) == 2 and np.hypot(*(goals[0] - goals[1])) >= 0.3
    assert np.allclose(state.ctx.goal_xy, goals[0])
    far = {"rgb": np.zeros((8, 8, 3), np.uint8), "pose": start.astype(np.float32)}
    policy.act_batch([state], [far], [{}])
    assert state.goal_index == 0                                   # not there yet: the same place
    there = {"rgb": far["rgb"], "pose": np.array([*goals[0], 0.0], np.float32)}
    policy.act_batch([state], [there], [{}])
    assert state.goal_index == 1 and np.allclose(state.ctx.goal_xy, goals[1])
    policy.act_batch([state], [{"rgb": far["rgb"], "pose": np.array([*goals[1], 0.0], np.float32)}], [{}])
    assert state.goal_index == 1                                   # the last place: it stays
    assert policy.episode_log(state)["goal_hypothesis"].tolist() == [0, 1, 1]
