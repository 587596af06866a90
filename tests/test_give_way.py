"""The social_wm_plus row's give-way (socialwm.planner.give_way): a robot that would stand within a pedestrian's
personal space turns until it looks where it goes, then walks out of it, clear of walls and other people; near
pedestrians it takes no step outside the camera's view."""
import math

import numpy as np
import torch
from test_depth_guard import BACK, STAND, chunks
from test_planner import FakeEncoder, LineWorld  # the planner tests' stand-ins (M = 1 token)

from socialwm.eval.policy import EpisodeContext
from socialwm.planner.config import RecoveryConfig
from socialwm.planner.depth_guard import DepthGuard
from socialwm.planner.give_way import (
    BLIND_AFTER_STEPS,
    GIVE_WAY_SPEED,
    LOOKAHEAD_STEPS,
    VIEW_MARGIN_RAD,
    give_way_action,
    give_way_direction,
    in_view,
    with_edge_hypotheses,
)
from socialwm.planner.recovery import integrate_pose
from socialwm.planner.social_wm import SocialWMPolicy
from socialwm.sim import geodesic as G
from socialwm.sim.config import RobotConfig, SimConfig
from socialwm.sim.floorplan import boxes_to_segments

GREY = (200, 200, 200)
H, HFOV, KEEP = 4, math.radians(90.0), 0.7              # H: the planner's horizon (its chunks')
L = LOOKAHEAD_STEPS                                      # the give-way's
NEAR = [0.6 * math.cos(math.radians(40)), 0.6 * math.sin(math.radians(40))]   # 0.6 m away, 40 degrees left: in view
ROBOT = RobotConfig()


def grid_of(extra_boxes=()):
    """The robot's NavGrid of a 10 x 10 m room around the origin with `extra_boxes` (x0, y0, x1, y1) inside."""
    boxes = [(-5.1, -5.1, 5.1, -5.0), (-5.1, 5.0, 5.1, 5.1), (-5.1, -5.0, -5.0, 5.0), (5.0, -5.0, 5.1, 5.0),
             *extra_boxes]
    walls, _, _, polygons = boxes_to_segments([(*b, 0, GREY) for b in boxes])
    return G.build_grid(walls, polygons, (-5.2, -5.2, 5.2, 5.2), ROBOT.radius_m, 0.1)


def standing(xy):
    """(J, L + 1, 2) pedestrians standing at xy (J, 2)."""
    return np.repeat(np.asarray(xy, np.float64)[:, None], L + 1, axis=1)


def give_way_until_clear(pose, ped_xy, grid, steps=40):
    """Apply the give-way action until it returns None; the poses it passed through and its actions."""
    poses, actions = [np.asarray(pose, np.float64)], []
    for _ in range(steps):
        a = give_way_action(poses[-1], standing(ped_xy), grid, ROBOT, L, 1.0, HFOV, KEEP)
        if a is None:
            break
        actions.append(a)
        poses.append(np.array(integrate_pose(poses[-1], a)))
    return np.stack(poses), actions


def test_no_pedestrian_within_personal_space_no_give_way():
    grid = grid_of()
    assert give_way_action([0, 0, 0], standing([[1.2, 0.0]]), grid, ROBOT, L, 1.0, HFOV, KEEP) is None
    assert give_way_action([0, 0, 0], np.zeros((0, L + 1, 2)), grid, ROBOT, L, 1.0, HFOV, KEEP) is None


def test_facing_a_pedestrian_it_turns_before_walking_then_walks_out_of_personal_space():
    grid, ped = grid_of(), np.array([NEAR])
    poses, actions = give_way_until_clear([0.0, 0.0, 0.0], ped, grid)
    assert actions and np.allclose(actions[0][:2], 0.0) and abs(actions[0][2]) > 0   # first a turn in place
    for a in actions:                                         # every translation lies within the camera's view
        assert in_view(a, HFOV)
    assert any(np.hypot(a[0], a[1]) > 0 for a in actions)
    assert np.hypot(*(poses[-1, :2] - ped[0])) >= 1.0         # out of the personal space, then it stops
    d = np.hypot(*(poses[:, :2] - ped[0]).T)
    assert np.all(np.diff(d) >= -1e-9)                        # never nearer the pedestrian


def test_it_steps_aside_rather_than_turn_its_back_and_is_out_of_personal_space_sooner():
    grid, ped = grid_of(), np.array([NEAR])                 # 40 degrees to its left
    a = math.remainder(give_way_direction([0.0, 0.0, 0.0], standing(ped), grid, ROBOT, L, 1.0, KEEP, HFOV), 2 * math.pi)
    assert -math.radians(60) < a < 0                          # to its right, one turn away (the farthest end: -112.5)
    poses, _ = give_way_until_clear([0.0, 0.0, 0.0], ped, grid)
    out = np.flatnonzero(np.hypot(*(poses[:, :2] - ped[0]).T) >= 1.0)
    assert out.size and out[0] <= 7                            # turning toward -112.5 degrees first: 8 steps


def test_a_wall_on_the_side_it_would_step_to_sends_it_elsewhere_never_near_the_wall():
    wall = (-2.0, -0.65, 2.0, -0.55)                          # 0.55 m to the robot's right (free: it steps there)
    grid, ped = grid_of([wall]), np.array([NEAR])
    poses, actions = give_way_until_clear([0.0, 0.0, 0.0], ped, grid)
    assert actions
    clear = grid.clearance_lower_bound(poses[:, :2])
    assert clear.min() >= ROBOT.radius_m                     # clear of the walls all the way
    assert np.hypot(*(poses[-1, :2] - ped[0])) >= 1.0         # and out of the personal space all the same


def test_it_does_not_walk_toward_a_second_pedestrian_nor_when_boxed_in():
    grid = grid_of()
    ahead, behind = [0.6, 0.0], [-0.75, 0.0]
    poses, _ = give_way_until_clear([0.0, 0.0, 0.0], np.array([ahead, behind]), grid)
    d_behind = np.hypot(*(poses[:, :2] - np.array(behind)).T)
    assert d_behind.min() >= min(KEEP, d_behind[0]) - 1e-9
    ring = np.array([[0.6 * math.cos(a), 0.6 * math.sin(a)] for a in np.linspace(0, 2 * math.pi, 8, endpoint=False)])
    assert give_way_action([0, 0, 0], standing(ring), grid, ROBOT, L, 1.0, HFOV, KEEP) is None   # nowhere: it stands


def test_it_does_not_walk_into_a_walking_pedestrians_path():
    grid, ahead = grid_of(), standing([[0.6, 0.0]])[0]
    crossing = np.array([-1.0, 0.3]) + np.array([0.23, 0.11]) * np.arange(L + 1)[:, None]   # behind it, walking across
    ped, pose = np.stack([ahead, crossing]), np.array([0.0, 0.0, math.pi])
    unguarded = give_way_direction(pose, ped, grid, ROBOT, L, 1.0, 0.0, HFOV)
    a = give_way_direction(pose, ped, grid, ROBOT, L, 1.0, KEEP, HFOV)

    def walk(angle):               # standing through the turn that brings the direction into view, then walking
        turn = max(abs(math.remainder(angle - pose[2], 2 * math.pi)) - (HFOV / 2 - VIEW_MARGIN_RAD), 0.0)
        steps = np.maximum(np.arange(1, L + 1) - math.ceil(turn / ROBOT.yaw_max_rad - 1e-9), 0)
        return GIVE_WAY_SPEED * ROBOT.fwd_max_m * steps[:, None] * [math.cos(angle), math.sin(angle)]

    def nearer(angle):             # the steps that bring it within KEEP of the crossing one, nearer than standing
        d, d_stand = np.hypot(*(walk(angle) - crossing[1:]).T), np.hypot(*crossing[1:].T)
        return bool(np.any((d < KEEP) & (d < d_stand)))

    assert unguarded is not None and nearer(unguarded)          # the farthest end alone walks into its path
    assert a is not None and not nearer(a)


def test_in_view_and_edge_hypotheses():
    assert in_view([0.25, 0.0, 0.3], HFOV) and in_view([0.0, 0.0, 0.35], HFOV) and in_view([0.2, 0.05, 0], HFOV)
    assert not in_view([-0.1, 0.0, 0.0], HFOV) and not in_view([0.0, 0.1, 0.0], HFOV)
    ped = standing([[1.0, 0.0], [0.0, 1.0]])
    out = with_edge_hypotheses([0.0, 0.0, 0.0], ped, np.array([1, 0]))       # the first was cut by the left edge
    assert out.shape == (3, L + 1, 2)
    assert np.allclose(out[2, 0], [math.cos(math.radians(20)), math.sin(math.radians(20))])


def policy_with(proposed, personal_space_m):
    """A social_wm_plus policy over LineWorld whose proposer offers `proposed` chunks; guard and give-way on."""
    from socialwm.sim.scene import make_scene

    class Fixed:
        def start(self, rng):
            return None

        def propose_batch(self, states, z_now, a_hist, k, score_fn):
            return chunks(*proposed).expand(len(states), len(proposed), H, 3)

    class World(LineWorld):
        class cfg(LineWorld.cfg):
            horizon_len = H

    rec = RecoveryConfig(depth_guard=True, route_candidates=False, primitives=False, personal_space_m=personal_space_m)
    policy = SocialWMPolicy(World(), FakeEncoder(), Fixed(), len(proposed), tau=0.3, jpeg_quality=None,
                            recovery_cfg=rec, robot_cfg=ROBOT, guard=DepthGuard(rec, SimConfig()))
    scene = make_scene("home", "test", 0)
    grid = G.get_grid(scene, ROBOT.radius_m, 0.1)
    pose = next(np.array([x, y, 0.0]) for x, y in grid.node_xy
                if grid.clearance_lower_bound(np.array([[x, y]]))[0] > 0.9)
    goal = pose[:2] + np.array([2.5, 0.0])
    policy.reset(EpisodeContext(spec={"family": "home", "split": "test", "scene_index": 0},
                                goal_setting="final_position", goal_xy=goal, route=np.stack([pose[:2], goal]),
                                nav_grid=grid, goal_field=G.distance_field(grid, goal)))
    return policy, pose


def test_the_policy_gives_way_instead_of_standing_and_drops_a_blind_step_near_a_pedestrian():
    obs_img = np.zeros((8, 8, 3), np.uint8)
    for proposed in ([STAND], [BACK]):                        # standing, or backing off blind
        policy, pose = policy_with(proposed, 1.0)
        info = {"robot_pose": pose, "humans": (pose[:2] + NEAR)[None]}
        action = policy.act({"rgb": obs_img, "pose": pose.astype(np.float32)}, info)
        assert policy.episode_log()["give_way"].tolist() == [True]
        assert np.allclose(action[:2], 0.0) and abs(action[2]) > 0   # it turns to look where it will go
    policy, pose = policy_with([BACK], 1.0)                   # nobody near: the planner's step stands
    action = policy.act({"rgb": obs_img, "pose": pose.astype(np.float32)}, {"robot_pose": pose,
                                                                           "humans": np.zeros((0, 2))})
    assert np.allclose(action, BACK[0]) and policy.episode_log()["give_way"].tolist() == [False]


def test_after_giving_way_it_takes_no_blind_step_for_a_while_even_once_the_pedestrian_is_forgotten():
    policy, pose = policy_with([BACK], 1.0)                   # the planner keeps backing off blind
    obs = {"rgb": np.zeros((8, 8, 3), np.uint8), "pose": pose.astype(np.float32)}
    policy.act(obs, {"robot_pose": pose, "humans": (pose[:2] + NEAR)[None]})
    nobody = {"robot_pose": pose, "humans": np.zeros((0, 2))}  # then out of sight (behind it, say)
    actions = np.stack([policy.act(obs, nobody) for _ in range(BLIND_AFTER_STEPS + 12)])
    log = policy.episode_log()
    last = int(np.flatnonzero(log["give_way"]).max())
    assert last < BLIND_AFTER_STEPS                          # it gave way while the memory held the pedestrian
    blind = np.arange(1, len(actions) + 1) - last <= BLIND_AFTER_STEPS
    assert np.any(blind & (log["guard_tracks"][1:] == 0))     # steps it dropped with no pedestrian remembered
    assert np.allclose(actions[blind & ~log["give_way"][1:].astype(bool), :2], 0.0)
    assert np.allclose(actions[~blind], BACK[0])              # afterwards the planner's step stands


def test_without_personal_space_the_row_stands_as_before():
    policy, pose = policy_with([STAND], 0.0)
    info = {"robot_pose": pose, "humans": (pose[:2] + NEAR)[None]}
    action = policy.act({"rgb": np.zeros((8, 8, 3), np.uint8), "pose": pose.astype(np.float32)}, info)
    assert np.allclose(action, 0.0) and "give_way" not in policy.episode_log()
    assert torch.is_tensor(policy.state.last_plan["chunks"])


def test_the_report_counts_the_give_way_steps(tmp_path):
    from socialwm.report.eval import recovery_line

    (tmp_path / "episodes").mkdir()
    for i, gave in enumerate(([True, False, False, False], [False] * 4)):
        np.savez(tmp_path / "episodes" / f"e{i}.npz", recovery_mode=np.zeros(4, np.int32), give_way=np.array(gave),
                 guard_refused=np.zeros(4, np.int32), n_admissible=np.ones(4, np.int32))
    line = recovery_line(tmp_path)
    assert "give way" in line and "on 12.5% of the steps, in 50% of the episodes" in line
    np.savez(tmp_path / "episodes" / "e0.npz", recovery_mode=np.zeros(4, np.int32))
    np.savez(tmp_path / "episodes" / "e1.npz", recovery_mode=np.zeros(4, np.int32))
    assert "give" not in recovery_line(tmp_path)
