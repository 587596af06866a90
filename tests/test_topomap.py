"""The topological memory's claims (paper section 3, subgoals): nodes every spacing metres along
the reference route with the goal last, the subgoal is the node after the robot's current one,
progress never goes backward, and every node has its own pedestrian-free view."""
import numpy as np
import pytest

from socialwm.eval.topomap import TopologicalMemory, render_goal_image, render_node_images
from socialwm.sim.config import CameraConfig, HumanConfig, SimConfig
from socialwm.sim.env import SocialNavEnv

L_ROUTE = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.1]])      # 5.1 m, turns left at (3, 0)


def test_nodes_every_spacing_along_the_route_and_the_goal_last():
    mem = TopologicalMemory.from_route(L_ROUTE, spacing_m=1.0)
    expected_xy = [[0, 0], [1, 0], [2, 0], [3, 0], [3, 1], [3, 2.1]]
    np.testing.assert_allclose(mem.node_xy, expected_xy, atol=1e-12)
    np.testing.assert_allclose(mem.arc_m, [0, 1, 2, 3, 4, 5.1])
    assert mem.node_poses.shape == (6, 3)
    # yaw: along the leg leaving the node; the goal keeps the last leg's direction
    np.testing.assert_allclose(mem.node_poses[:, 2], [0, 0, 0, np.pi / 2, np.pi / 2, np.pi / 2])
    np.testing.assert_allclose(mem.goal_xy, L_ROUTE[-1])


def test_a_node_crowding_the_goal_is_dropped():
    mem = TopologicalMemory.from_route(np.array([[0.0, 0.0], [2.1, 0.0]]), spacing_m=1.0)
    np.testing.assert_allclose(mem.node_xy[:, 0], [0.0, 1.0, 2.1])    # no node at 2.0
    single = TopologicalMemory.from_route(np.array([[1.0, 2.0], [1.0, 2.0]]), spacing_m=1.0)
    assert len(single) == 1 and np.allclose(single.goal_xy, [1.0, 2.0])


def test_the_subgoal_is_the_next_node_and_progress_is_monotone():
    mem = TopologicalMemory.from_route(L_ROUTE, spacing_m=1.0)
    assert mem.subgoal([0.1, 0.05])[0] == 1
    k, xy = mem.subgoal([1.1, -0.1])                          # at node 1 -> node 2
    assert k == 2 and np.allclose(xy, [2.0, 0.0])
    # stepping back (dodging) does not move the subgoal back
    assert mem.current_node([0.0, 0.0]) == 1
    assert mem.subgoal([0.2, 0.0])[0] == 2
    # walk the route: the current node never decreases, the subgoal is always current + 1
    path = np.concatenate([np.column_stack([np.linspace(0, 3, 31), np.zeros(31)]),
                           np.column_stack([np.full(22, 3.0), np.linspace(0, 2.1, 22)])])
    mem.reset()
    nodes = []
    for p in path:
        k, _ = mem.subgoal(p)
        nodes.append(mem.current)
        assert k == min(mem.current + 1, len(mem) - 1)
    assert np.all(np.diff(nodes) >= 0)
    assert nodes[-1] == len(mem) - 1 and mem.subgoal(path[-1])[0] == len(mem) - 1  # goal stays


def test_progress_does_not_jump_across_a_u_turn():
    """On a U-shaped route the robot near the start is also near the route's far end."""
    u_route = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [0.0, 1.0]])
    mem = TopologicalMemory.from_route(u_route, spacing_m=1.0)
    assert mem.current_node([0.05, 0.45]) <= mem.max_jump_nodes


def test_bad_routes_are_refused():
    with pytest.raises(ValueError):
        TopologicalMemory.from_route(np.zeros((0, 2)), 1.0)
    with pytest.raises(ValueError):
        TopologicalMemory.from_route(L_ROUTE, 0.0)


def test_node_images_show_each_node_without_pedestrians():
    cam = CameraConfig(width=32, height=24)
    cfg = SimConfig(split="test", n_scenes=2, camera=cam, humans=HumanConfig(min_count=0, max_count=0))
    env = SocialNavEnv(cfg, mode="eval", render_obs=True)
    _, info = env.reset(seed=0, options={"scene_index": 0})
    mem = TopologicalMemory.from_route(info["route"], spacing_m=1.0)
    images = render_node_images(mem, env.scene, cam, "home")
    assert images.shape == (len(mem), 24, 32, 3) and images.dtype == np.uint8
    assert len(mem) >= 3
    assert all(not np.array_equal(images[k], images[k + 1]) for k in range(len(mem) - 1))
    goal = render_goal_image(mem, env.scene, cam, "home")
    np.testing.assert_array_equal(goal, images[-1])
    # node 0 is the start, seen as the robot would see it when facing along the route
    spec = dict(env.episode_spec(), start=mem.node_poses[0].tolist())
    obs, _ = env.reset(options={"episode": spec})
    np.testing.assert_array_equal(obs["rgb"], images[0])
