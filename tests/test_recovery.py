"""The social_wm_plus row's recovery (socialwm.planner.recovery) on a constructed doorway standoff.

A corridor with a wall across it and a 1 m door. A pedestrian waits on the far side of the door
while the robot is within `PED_WAIT_M` of it, as our pedestrians stop short of a robot that stands
in their way; the fake world model imagines that any forward motion toward a pedestrian less than
1 m ahead is blocked (a high residual, so inadmissible). The paper's planner then waits for the
pedestrian and the pedestrian for the robot, to the time limit; the extension detects that it makes
no progress, backs off, holds while the pedestrian passes, and gets through.
"""
import math

import numpy as np
import pytest
import torch
from test_planner import FakeEncoder, LineWorld  # the planner tests' stand-ins (M = 1 token)

from socialwm.eval.policy import EpisodeContext
from socialwm.planner.config import RecoveryConfig
from socialwm.planner.recovery import BACKOFF, HOLD, Recovery, blocked_field, primitives, pursuit_chunk, yield_targets
from socialwm.planner.social_wm import SocialWMPolicy
from socialwm.sim import geodesic as G
from socialwm.sim.config import RobotConfig
from socialwm.sim.floorplan import boxes_to_segments

H, M, D = 4, 1, 3
PED_WAIT_M = 1.2
T_WALL = 0.1


def corridor(doors=((0.5, 1.5),)):
    """An 8 x 2 m corridor, a wall across it at x = 4 with the given door openings (y ranges)."""
    grey = (200, 200, 200)
    boxes = [(-T_WALL, -T_WALL, 8 + T_WALL, 0, 0, grey), (-T_WALL, 2, 8 + T_WALL, 2 + T_WALL, 0, grey),
             (-T_WALL, 0, 0, 2, 0, grey), (8, 0, 8 + T_WALL, 2, 0, grey)]
    edges = [0.0] + [y for door in doors for y in door] + [2.0]
    for lo, hi in zip(edges[::2], edges[1::2]):
        if hi > lo:
            boxes.append((3.95, lo, 4.05, hi, 0, (1, 1, 1)))
    walls, _, _, polygons = boxes_to_segments(boxes)
    return G.build_grid(walls, polygons, (-T_WALL, -T_WALL, 8 + T_WALL, 2 + T_WALL), 0.25, 0.1)


class Standoff:
    """The robot's pose and one pedestrian, stepped by the test; `blocked(pose)` is what the fake world
    model's imagination knows: a pedestrian less than 1 m ahead of the robot and within 0.6 m aside."""

    def __init__(self, with_pedestrian=True):
        self.robot = np.array([1.0, 1.0, 0.0])
        self.ped = np.array([4.8, 1.0]) if with_pedestrian else None
        self.route = [np.array([4.0, 1.0]), np.array([3.3, 1.8])]     # through the door, then aside
        self.actions = []                                             # the robot's, one per step

    def blocked(self, pose) -> bool:
        if self.ped is None:
            return False
        d = self.ped - pose[:2]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        ahead, aside = c * d[0] + s * d[1], -s * d[0] + c * d[1]
        return 0.0 < ahead < 1.0 and abs(aside) < 0.6

    def step(self, action):
        self.actions.append(np.asarray(action, np.float64))
        x, y, th = self.robot
        c, s = math.cos(th), math.sin(th)
        self.robot = np.array([x + c * action[0] - s * action[1], y + s * action[0] + c * action[1], th + action[2]])
        if self.ped is not None and self.route and np.hypot(*(self.ped - self.robot[:2])) > PED_WAIT_M:
            d = self.route[0] - self.ped
            n = float(np.hypot(*d))
            self.ped = self.route.pop(0) if n <= 0.25 else self.ped + 0.25 * d / n


class CorridorWorld(LineWorld):
    """The planner tests' fake world model on a line (latent = distance travelled, the inverse dynamics
    reads the motion back), where forward motion is imagined as not happening while the standoff blocks."""

    class cfg(LineWorld.cfg):
        horizon_len = H

    def __init__(self, world: Standoff):
        super().__init__()
        self.world = world

    def rollout(self, z_ctx, a_ctx, a_future):
        fwd = a_future[..., 0]
        realized = fwd.clamp(max=0.0) if self.world.blocked(self.world.robot) else fwd
        z = torch.zeros(a_future.shape[0], a_future.shape[1], M, D)
        z[..., 0, 0] = z_ctx[:, -1:, 0, 0] + torch.cumsum(realized, dim=1)
        return z


class StraightProposer:
    """Forward chunks only (the behaviour data holds no retreat)."""

    def start(self, rng):
        return None

    def propose_batch(self, states, z_now, a_hist, k, score_fn):
        chunks = torch.tensor([[[0.25, 0, 0]] * H, [[0.1, 0, 0]] * H], dtype=torch.float32)
        return chunks.expand(len(states), *chunks.shape)


def play(recovery: RecoveryConfig | None, with_pedestrian=True, max_steps=200):
    world = Standoff(with_pedestrian)
    grid = corridor()
    goal = np.array([7.0, 1.0])
    policy = SocialWMPolicy(CorridorWorld(world), FakeEncoder(), StraightProposer(), 2, tau=0.3,
                            jpeg_quality=None, position_distance="geodesic", recovery_cfg=recovery,
                            robot_cfg=RobotConfig())
    route = np.array([[1.0, 1.0], [4.0, 1.0], [7.0, 1.0]])
    policy.reset(EpisodeContext(spec={}, goal_setting="final_position", goal_xy=goal, route=route,
                                nav_grid=grid, goal_field=G.distance_field(grid, goal)))
    for step in range(max_steps):
        policy.world_actions = world.actions
        if np.hypot(*(world.robot[:2] - goal)) < 0.2:
            return step, policy
        world.step(policy.act({"rgb": np.zeros((8, 8, 3), np.uint8), "pose": world.robot.copy()}, {}))
        policy.world_actions = world.actions
    return None, policy


def test_the_paper_planner_waits_in_the_doorway_standoff_until_the_time_limit():
    steps, policy = play(None)
    assert steps is None
    assert np.mean(policy.episode_log()["fallback"]) > 0.8            # it stood still almost all the time


def test_the_extension_backs_off_lets_the_pedestrian_pass_and_gets_through():
    steps, policy = play(RecoveryConfig())
    assert steps is not None
    modes = policy.episode_log()["recovery_mode"]
    assert BACKOFF in modes and HOLD in modes
    assert policy.state.recovery.detections >= 1


def test_the_detector_does_not_fire_on_an_unobstructed_route():
    steps, policy = play(RecoveryConfig(), with_pedestrian=False)
    assert steps is not None
    assert policy.state.recovery.detections == 0
    assert set(policy.episode_log()["recovery_mode"].tolist()) == {0}


def test_replanning_goes_around_a_blocked_door_and_gives_up_on_the_only_one():
    goal = np.array([7.0, 1.0])
    two = corridor(doors=((0.2, 0.9), (1.1, 1.8)))      # two doors, at y = 0.55 and y = 1.45
    field = G.distance_field(two, goal)
    robot = np.array([3.4, 1.45])
    detour, point = blocked_field(field, robot, block_ahead_m=0.6, block_radius_m=0.4)
    assert detour is not None and point[1] > 1.0          # the upper door, the one straight ahead, is cut
    assert detour.distance(robot) > field.distance(robot) + 0.5
    assert math.isfinite(detour.distance(np.array([4.6, 0.55])))
    one = corridor()
    none, _ = blocked_field(G.distance_field(one, goal), np.array([3.4, 1.0]), 0.6, 0.6)
    assert none is None                                   # no way around: the planner keeps its field


def test_a_second_detection_at_the_same_place_replans():
    rec = Recovery(RecoveryConfig(window_steps=3, backoff_steps=1, hold_steps=0, replan_radius_m=1.0,
                                  block_ahead_m=0.6, block_radius_m=0.4), RobotConfig(), H)
    goal = np.array([7.0, 1.0])
    field = G.distance_field(corridor(doors=((0.2, 0.9), (1.1, 1.8))), goal)
    rs, pose = rec.start(EpisodeContext({}, "final_position", goal, np.array([[3.4, 1.45], goal]))), \
        np.array([3.4, 1.45, 0.0])
    log = []
    for step in range(12):
        rec.update(rs, step, pose, field)
        log.append((rs.detections, rs.replans))
    first = next(i for i, (_, r) in enumerate(log) if r)
    assert log[first] == (2, 1)                   # the first detection yields, the second replans
    assert log[first - 1] == (1, 0) and rs.detour is not None


def test_yield_primitives_back_off_and_step_aside_within_the_action_bounds():
    robot = RobotConfig()
    p = primitives(robot, H)
    assert p.shape == (5, H, 3)
    assert float(p[..., 0].min()) == pytest.approx(robot.fwd_min_m) and float(p[..., 0].max()) == 0.0
    assert float(p[..., 1].abs().max()) == pytest.approx(robot.lat_max_m)


def test_route_chunks_follow_the_map_route_at_full_and_half_speed():
    goal = np.array([7.0, 1.0])
    route = np.array([[1.0, 1.0], [4.0, 1.0], [7.0, 1.0]])
    rec = Recovery(RecoveryConfig(), RobotConfig(), H)
    rs = rec.start(EpisodeContext({}, "final_position", goal, route))
    full, half = rec.route_chunks(rs, 0, np.array([1.0, 1.0, 0.0]), goal)
    from socialwm.kinematics import integrate_chunk

    end_full = integrate_chunk(full[None], torch.tensor([1.0, 1.0, 0.0]))[0, -1]
    end_half = integrate_chunk(half[None], torch.tensor([1.0, 1.0, 0.0]))[0, -1]
    assert float(end_full[0]) == pytest.approx(1.0 + H * RobotConfig().fwd_max_m, abs=1e-4)   # straight down the route
    assert float(end_half[0]) == pytest.approx(1.0 + H * RobotConfig().fwd_max_m / 2, abs=1e-4)
    assert abs(float(end_full[1]) - 1.0) < 1e-4


def test_each_mode_chooses_only_from_its_own_extra_chunks():
    rec = Recovery(RecoveryConfig(), RobotConfig(), H)
    rs = rec.start(EpisodeContext({}, "final_position", np.zeros(2), np.zeros((2, 2))))
    k = 3
    normal = rec.selectable(rs, k)
    assert normal.tolist() == [True] * k + [False] * 5 + [True] * 2       # no blind retreat while planning
    rs.mode = BACKOFF
    assert rec.selectable(rs, k).tolist() == [True] * k + [True] * 5 + [False] * 2
    assert rec.n_extra == 7


def test_turn_and_walk_yields_by_turning_and_walking_forward_then_gets_through():
    steps, policy = play(RecoveryConfig(yield_move="turn_and_walk", backoff_steps=12))
    assert steps is not None
    log = policy.episode_log()
    assert BACKOFF in log["recovery_mode"] and HOLD in log["recovery_mode"]
    # what it did while backing off: turning in place and walking forward only (what the world model saw)
    moves = np.asarray(policy.world_actions)[log["recovery_mode"] == BACKOFF]
    assert float(np.abs(moves[:, 2]).max()) > 0.3 and float(moves[:, 0].max()) > 0.1      # it turned and walked
    assert np.all(np.abs(moves[:, 1]) < 1e-9) and np.all(moves[:, 0] > -1e-9)


def test_turn_and_walk_targets_lie_beside_the_blocked_way_or_behind_it_on_free_map_cells():
    goal = np.array([7.0, 1.0])
    field = G.distance_field(corridor(), goal)
    beside = sorted(yield_targets(field, np.array([2.0, 1.0]), 0.8, 0.5, 0.35), key=lambda t: t[1])
    assert len(beside) == 2                                    # the corridor is 2 m wide: 0.5 m aside is free
    for t, y in zip(beside, (0.5, 1.5)):                       # square to the way (east), one each side
        assert abs(t[0] - 2.0) < 0.05 and abs(t[1] - y) < 0.01
    behind = yield_targets(field, np.array([2.0, 1.0]), 0.8, 0.8, 0.35)
    assert len(behind) == 2                                    # 0.8 m aside is too near the walls: back off at 135 deg
    for t in behind:
        assert abs(t[0] - (2.0 - 0.8 / math.sqrt(2))) < 0.05 and abs(abs(t[1] - 1.0) - 0.8 / math.sqrt(2)) < 0.05
    assert yield_targets(field, goal, 0.8, 0.5, 0.35) == []    # at the goal the way has no direction


def test_pursuit_chunk_turns_in_place_before_it_walks_and_never_moves_sideways_or_back():
    robot = RobotConfig()
    chunk = pursuit_chunk(np.zeros(3), np.array([0.0, 0.8]), robot, 6)
    fwd, lat, yaw = chunk.unbind(-1)
    assert torch.all(lat == 0) and torch.all(fwd >= 0)
    assert torch.all(fwd[:3] == 0) and float(fwd[3:].min()) > 0      # 90 degrees to turn at 0.35 rad per step
    assert torch.all(yaw >= 0) and float(yaw.max()) == pytest.approx(robot.yaw_max_rad)
    from socialwm.kinematics import integrate_chunk

    end = integrate_chunk(chunk[None], torch.zeros(3))[0, -1]
    assert float(torch.hypot(end[0], end[1] - 0.8)) < 0.8       # closer to the target, not past it


def test_turn_and_walk_needs_the_yield_chunks_slot():
    with pytest.raises(ValueError, match="needs primitives"):
        RecoveryConfig(yield_move="turn_and_walk", primitives=False)
    with pytest.raises(ValueError, match="must be one of"):
        RecoveryConfig(yield_move="sidestep")
