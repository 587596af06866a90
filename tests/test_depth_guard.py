"""The social_wm_plus row's depth guard (socialwm.planner.depth_guard): pedestrians found in the depth row
against the map, remembered out of view, and the candidates that walk into them refused."""
import numpy as np
import torch
from test_planner import FakeEncoder, LineWorld  # the planner tests' stand-ins (M = 1 token)

from socialwm.eval.policy import EpisodeContext
from socialwm.planner.config import RecoveryConfig
from socialwm.planner.depth_guard import DepthGuard
from socialwm.planner.social_wm import SocialWMPolicy
from socialwm.sim.config import RobotConfig, SimConfig
from socialwm.sim.floorplan import boxes_to_segments

GREY = (200, 200, 200)
FORWARD = [[0.25, 0.0, 0.0]] * 4
STAND = [[0.0, 0.0, 0.0]] * 4
BACK = [[-0.1, 0.0, 0.0]] * 4
TURN = [[0.0, 0.0, 0.35]] * 4
RIGHT = [[0.0, -0.1, 0.0]] * 4                      # lateral, to the robot's right


def room(inner_wall=False):
    """A 10 x 10 m room around the origin; optionally a wall across x = 1.5 (y in [-1, 1])."""
    boxes = [(-5.1, -5.1, 5.1, -5.0, 0, GREY), (-5.1, 5.0, 5.1, 5.1, 0, GREY),
             (-5.1, -5.0, -5.0, 5.0, 0, GREY), (5.0, -5.0, 5.1, 5.0, 0, GREY)]
    if inner_wall:
        boxes.append((1.5, -1.0, 1.6, 1.0, 0, GREY))
    return boxes_to_segments(boxes)[0]


def guard(**kw):
    return DepthGuard(RecoveryConfig(depth_guard=True, **kw), SimConfig())


def chunks(*cs):
    return torch.tensor(cs, dtype=torch.float32)


def test_a_pedestrian_in_view_is_found_at_its_centre_and_walls_are_not_pedestrians():
    g, walls, pose = guard(), room(), np.array([0.0, 0.0, 0.0])
    gs = g.start(walls)
    g.sense(gs, 0, pose, np.zeros((0, 2)))
    assert gs.tracks == []
    gs = g.start(walls)
    g.sense(gs, 0, pose, np.array([[2.0, 0.5]]))
    assert len(gs.tracks) == 1
    assert np.hypot(gs.tracks[0].x - 2.0, gs.tracks[0].y - 0.5) < 0.1


def test_a_pedestrian_off_the_cameras_axis_is_found_at_its_centre_not_toward_the_views_edge():
    import math

    g, walls, pose = guard(), room(), np.array([0.0, 0.0, 0.0])
    for r, bearing in ((0.63, -25.0), (1.5, 30.0), (0.8, 40.0), (2.0, -10.0)):
        p = r * np.array([math.cos(math.radians(bearing)), math.sin(math.radians(bearing))])
        gs = g.start(walls)
        g.sense(gs, 0, pose, p[None])
        assert len(gs.tracks) == 1 and np.hypot(gs.tracks[0].x - p[0], gs.tracks[0].y - p[1]) < 0.05, (r, bearing)


def test_a_pedestrian_behind_a_wall_or_outside_the_field_of_view_is_not_seen():
    g, pose = guard(), np.array([0.0, 0.0, 0.0])
    gs = g.start(room(inner_wall=True))
    g.sense(gs, 0, pose, np.array([[3.0, 0.0], [0.0, 2.0], [-2.0, 0.0]]))   # behind the wall, beside, behind
    assert gs.tracks == []


def test_walking_into_a_pedestrian_ahead_is_refused_standing_backing_off_and_turning_are_not():
    g, pose = guard(), np.array([0.0, 0.0, 0.0])
    gs = g.start(room())
    g.sense(gs, 0, pose, np.array([[0.9, 0.0]]))
    refused = g.refused(gs, pose, chunks(FORWARD, STAND, BACK, TURN)).tolist()
    assert refused == [True, False, False, False]


def test_an_unobstructed_way_refuses_nothing():
    g, pose = guard(), np.array([0.0, 0.0, 0.0])
    gs = g.start(room())
    g.sense(gs, 0, pose, np.array([[3.0, 2.5]]))          # in view, far from every chunk
    assert not g.refused(gs, pose, chunks(FORWARD, STAND, BACK, TURN, RIGHT)).any()


def test_a_pedestrian_seen_then_out_of_view_is_remembered_for_memory_steps_then_forgotten():
    g, ped = guard(guard_memory_steps=8), np.array([[0.9, 0.0]])
    gs = g.start(room())
    g.sense(gs, 0, np.array([0.0, 0.0, 0.0]), ped)
    facing_left = np.array([0.0, 0.0, np.pi / 2])          # turned away: the pedestrian is on its right
    for step in range(1, 9):
        g.sense(gs, step, facing_left, ped)
        assert len(gs.tracks) == 1, step
        assert bool(g.refused(gs, facing_left, chunks(RIGHT, STAND))[0]), step
    g.sense(gs, 9, facing_left, ped)
    assert gs.tracks == []
    assert not g.refused(gs, facing_left, chunks(RIGHT)).any()


def test_a_track_is_dropped_when_the_camera_sees_past_where_it_should_be():
    g, pose = guard(), np.array([0.0, 0.0, 0.0])
    gs = g.start(room())
    g.sense(gs, 0, pose, np.array([[2.0, 0.0]]))
    g.sense(gs, 1, pose, np.zeros((0, 2)))                  # it left: the ray reaches the far wall
    assert gs.tracks == []


def test_a_walking_pedestrian_gets_its_velocity_and_is_met_where_it_will_be():
    g, pose = guard(), np.array([0.0, 0.0, 0.0])
    gs = g.start(room())
    for step in range(4):                                  # walks toward the robot at 1 m/s
        g.sense(gs, step, pose, np.array([[3.0 - 0.25 * step, 0.0]]))
    t = gs.tracks[0]
    assert len(gs.tracks) == 1 and -1.1 < t.vx < -0.7 and abs(t.vy) < 0.1
    # 2.25 m ahead and closing: a full-speed chunk meets it, standing lets it stop short
    assert g.refused(gs, pose, chunks(FORWARD, STAND)).tolist() == [True, False]


def test_the_policy_senses_through_the_depth_row_and_waits_when_every_candidate_is_refused():
    from socialwm.sim import geodesic as G
    from socialwm.sim.render import depth_scan
    from socialwm.sim.scene import make_scene

    class Ahead:                                           # forward chunks only
        def start(self, rng):
            return None

        def propose_batch(self, states, z_now, a_hist, k, score_fn):
            return chunks(FORWARD, [[0.1, 0.0, 0.0]] * 4).expand(len(states), 2, 4, 3)

    class World(LineWorld):
        class cfg(LineWorld.cfg):
            horizon_len = 4

    scene = make_scene("home", "test", 0)
    grid = G.get_grid(scene, 0.25, 0.1)
    rec = RecoveryConfig(depth_guard=True, route_candidates=False, primitives=False)
    g = DepthGuard(rec, SimConfig())
    policy = SocialWMPolicy(World(), FakeEncoder(), Ahead(), 2, tau=0.3, jpeg_quality=None, recovery_cfg=rec,
                            robot_cfg=RobotConfig(), guard=g)
    # a free spot whose middle rays see at least 2 m of free floor ahead (+x)
    pose = next(np.array([x, y, 0.0]) for x, y in grid.node_xy
                if depth_scan(scene.walls, (x, y, 0.0), np.zeros((0, 2)), g.xc, 10.0)[16:48].min() > 2.0)
    goal = pose[:2] + np.array([2.5, 0.0])
    policy.reset(EpisodeContext(spec={"family": "home", "split": "test", "scene_index": 0},
                                goal_setting="final_position", goal_xy=goal, route=np.stack([pose[:2], goal]),
                                nav_grid=grid, goal_field=G.distance_field(grid, goal)))
    obs = {"rgb": np.zeros((8, 8, 3), np.uint8), "pose": pose.astype(np.float32)}
    action = policy.act(obs, {"robot_pose": pose, "humans": (pose[:2] + [0.8, 0.0])[None]})
    log = policy.episode_log()
    assert log["guard_tracks"].tolist() == [1] and log["guard_refused"].tolist() == [2]
    assert np.allclose(action, 0.0)                        # every candidate refused: it waits
    action = policy.act(obs, {"robot_pose": pose, "humans": np.zeros((0, 2))})   # gone: seen past
    log = policy.episode_log()
    assert log["guard_tracks"].tolist() == [1, 0] and log["guard_refused"].tolist() == [2, 0]
    assert action[0] > 0
